/*
 * The model's variables, as the build describes them (resources/fmi2_variables.txt), and the
 * values the front end holds for them: every variable's current value lives here, in C, so that
 * fmi2Get and fmi2Set are served without calling into Python. Generic: nothing of any model.
 *
 * THE CONTRACT of resources/fmi2_variables.txt: the build writes it
 * (components/build/variables.py: variable_table; for FMI 3.0 also
 * components/build/fmi3_description.py), model_load below reads it, and
 * tests/test_build_package.py holds the two to it by a round trip over every FMU.
 * UTF-8 text, one record a line, fields separated by one TAB, lines end with LF; a line of an
 * unknown kind or with another number of fields is ignored. At most 4095 bytes a line.
 *
 *   guid        GUID                    the model description's guid (FMI 3.0: its
 *                                       instantiationToken), checked at instantiation.
 *   slave       MODULE  CLASS           the slave the front end imports: the module (in the
 *                                       FMU's own package) and the class it defines.
 *   category    NAME                    one per LogCategories/Category, in their order.
 *   var         TYPE VR CAUSALITY VARIABILITY NAME
 *                                       one per ScalarVariable, in ModelVariables order: the
 *                                       k-th var line is variable k (1-based) of the lines below.
 *                 TYPE        R Real, I Integer, E Integer declared as an Enumeration,
 *                             B Boolean, S String;
 *                 VR          the value reference, decimal;
 *                 CAUSALITY   p parameter, c calculatedParameter, i input, o output, l local,
 *                             x independent (FMI 2.0's default: local);
 *                 VARIABILITY c constant, f fixed, t tunable, d discrete, n continuous
 *                             (FMI 2.0's default: continuous);
 *                 NAME        the variable's name (may hold anything but TAB and newline).
 *   depends     OUTPUT [KNOWN...]       per ModelStructure/Outputs/Unknown that lists its
 *                                       dependencies (an empty list: depends on none): the
 *                                       output's index, then those of the knowns it depends on,
 *                                       1-based var-line indices, after all var lines. An output
 *                                       without a depends line depends on every known.
 *   independent VR                      FMI 3.0 only: the value reference of the independent
 *                                       variable (time), which the front end serves itself.
 */
#ifndef PYFMU_MODEL_TABLE_H
#define PYFMU_MODEL_TABLE_H

#include <stddef.h>

#include "fmi2Functions.h"

enum { TYPE_REAL, TYPE_INTEGER, TYPE_BOOLEAN, TYPE_STRING, N_TYPES };

typedef struct {
    int type;         /* TYPE_* */
    char causality;   /* p parameter, c calculatedParameter, i input, o output, l local, x independent */
    char variability; /* c constant, f fixed, t tunable, d discrete, n continuous */
    fmi2ValueReference vr;
    size_t slot;      /* position among the variables of its type (the value arrays' index) */
    int enumeration;  /* an Integer declared as an Enumeration (type letter E) */
    char *name;
    /* An output's dependencies (ModelStructure/Outputs): indices into Model.vars of the knowns
     * it depends on; all_knowns when the model description lists none (FMI 2.0: every known). */
    size_t *deps;
    size_t n_deps;
    int all_knowns;
} Variable;

typedef struct {
    char guid[256];
    char slave_module[512]; /* the module that defines the slave class, and the class */
    char slave_class[256];
    Variable *vars;
    size_t n_vars;
    size_t n_of_type[N_TYPES];
    char **categories;
    size_t n_categories;
    int loaded; /* 1 once the whole table was read */
    /* "independent VR": the independent variable (time) that an FMI 3.0 description declares;
     * the front end serves it itself (the slave has no such variable). */
    int has_independent;
    fmi2ValueReference independent_vr;
    /* Per type: value reference -> index into vars + 1 (0: none), when the largest value
     * reference is small enough for a direct table; else a linear search. */
    unsigned *index[N_TYPES];
    size_t index_size[N_TYPES];
} Model;

/* Read dir/fmi2_variables.txt into m (zeroed); m->loaded tells whether it was complete. */
void model_load(Model *m, const char *dir);
void model_free(Model *m);
/* The variable of this type and value reference; NULL if none, with *other_type the variable of
 * another type that has it, if any. */
const Variable *model_find(const Model *m, int type, fmi2ValueReference vr,
                           const Variable **other_type);
/* Whether the model computes the variable (the front end must ask the slave for its value):
 * outputs, calculated parameters, locals and the independent variable. */
int model_computes(const Variable *v);
const char *type_name(int type);

/* --- values --------------------------------------------------------------------------------- */
typedef struct {
    double *reals;
    int *integers; /* fmi2Integer */
    int *booleans; /* fmi2Boolean */
    /* The slots set since the values were last handed to the slave, per type (Real, Integer,
     * Boolean), each slot once, in the order first set. */
    size_t *dirty[3];
    size_t n_dirty[3];
    unsigned char *is_dirty[3];
} Values;

int values_init(Values *v, const Model *m);
void values_free(Values *v);
/* Store a value set by the importer and remember it for the next exchange with the slave. */
void values_set(Values *v, int type, size_t slot, const void *value, size_t i);
void values_clear_dirty(Values *v);
size_t values_n_dirty(const Values *v);

#endif
