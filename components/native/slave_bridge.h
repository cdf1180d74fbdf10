/*
 * Calls into a pythonfmu slave object that derives from components/fmi_support.GuardedSlave.
 * The front end holds every variable's value (model_table.h) and exchanges them with the slave
 * in one call per step (slave_step) or per update of the computed values (slave_sync): the
 * values set since the last exchange go in, the computed ones come back. The life-cycle calls,
 * FMU states and Strings are pythonfmu's own methods, made as pythonfmu's binary makes them.
 * Every function takes the GIL for its duration; none lets a Python exception escape: an
 * exception is reported to the instance's log sink as an error.
 */
#ifndef PYFMU_SLAVE_BRIDGE_H
#define PYFMU_SLAVE_BRIDGE_H

#include <limits.h>
#include <stddef.h>

#include "model_table.h"
#include "python_runtime.h"

/* fmi2Status values, as the slave's Fmi2Status enumeration numbers them. */
enum { BRIDGE_OK = 0, BRIDGE_WARNING = 1, BRIDGE_DISCARD = 2, BRIDGE_ERROR = 3, BRIDGE_FATAL = 4 };

typedef void (*LogSink)(void *context, int status, const char *category, const char *message);

typedef struct {
    PyObject *cls;       /* the slave class */
    PyObject *object;    /* the slave instance */
    PyObject *log_queue; /* the instance's list of log messages */
    PyObject *strings;   /* the strings the last fmi2GetString returned, kept alive */
    PyObject *step;      /* the instance's bound _fmi_step and _fmi_sync */
    PyObject *sync;
    PyObject *package;   /* the FMU's package (see slave_bridge.c), counted as used by this instance */
    char package_name[256];
    PyObject **vr_objects[3]; /* per type (Real, Integer, Boolean) and slot: its value reference */
    size_t *computed[3];      /* per type: the slots the model computes, in slot order */
    size_t n_computed[3];
    const Model *model;
    LogSink sink;
    void *context;
    char instance_name[1024];
    char resources[PATH_MAX];
    int visible;
} Slave;

/* Import ``module`` from its package in ``resources`` (found there alone: nothing is put on
 * sys.path), take its class ``cls`` and make an instance. 1 on success; else 0, reported.
 * slave_destroy of the last instance of the package takes it out of sys.modules. */
int slave_create(Slave *s, const char *module, const char *cls);
/* A new instance of the same class, as fmi2Reset needs (pythonfmu does the same). */
int slave_renew(Slave *s);
void slave_destroy(Slave *s);

/* A method without arguments (enter_initialization_mode, exit_initialization_mode, terminate). */
int slave_call(Slave *s, const char *method);
int slave_setup_experiment(Slave *s, double start, int has_stop, double stop, int has_tolerance,
                           double tolerance);

/* Strings go to the slave call by call (pythonfmu's get_string and set_string). */
int slave_get_strings(Slave *s, const unsigned int vr[], size_t n, const char *values[]);
int slave_set_strings(Slave *s, const unsigned int vr[], size_t n, const char *const values[]);

/* Tell the slave which variables the front end holds (after slave_create or slave_renew). */
int slave_bind(Slave *s, const Model *m);
/* Every variable's value, from the slave (after slave_bind, and after a state was restored). */
int slave_pull_all(Slave *s, Values *v);
/* The computed variables' values, from the slave (after a life-cycle call). */
int slave_pull_computed(Slave *s, Values *v);
/* Hand over the values set since the last exchange and take back the computed ones, up to date:
 * one call into Python. */
int slave_sync(Slave *s, Values *v);
/* fmi2DoStep in one call into Python: the values set go in, the computed ones come back.
 * Returns 1 if the step was taken, 0 if refused or it raised (*raised tells which). */
int slave_step(Slave *s, Values *v, double t, double h, int *raised);

/* FMU states are the slave's own Python objects, held by reference. slave_set_state is 0 when
 * the slave refused the state (and left itself as it was). */
int slave_get_state(Slave *s, PyObject **state);
int slave_set_state(Slave *s, PyObject *state);
void slave_free_state(PyObject *state);
/* The serialized bytes: *size only when bytes is NULL, else exactly size bytes into it. */
int slave_serialize(Slave *s, PyObject *state, char *bytes, size_t *size);
/* The slave decodes the bytes at once: 0 (reported) if they are not one of its states. */
int slave_deserialize(Slave *s, const char *bytes, size_t size, PyObject **state);

#endif
