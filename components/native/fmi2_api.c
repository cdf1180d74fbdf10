/*
 * FMI 2.0 co-simulation functions of an FMU whose model is a pythonfmu slave in Python.
 *
 * Generic: it knows nothing about the model. The build compiles it with python_runtime.c
 * (finding and starting a Python), model_table.c (the variables and their values) and
 * slave_bridge.c (the calls into the slave) into binaries/linux64/<modelIdentifier>.so.
 *
 *  - The FMI 2.0 co-simulation state machine (FMI 2.0 section 4.2.4), one table (CALLS) of the
 *    states each call is allowed in: a call not allowed in the instance's state is refused with
 *    fmi2Error and a message that names the call and the state; fmi2Error moves the instance to
 *    the error state, which fmi2Reset, fmi2SetFMUstate or fmi2FreeInstance leave.
 *  - The values: every variable's value is held here. fmi2Get and fmi2Set of Reals, Integers
 *    and Booleans are served from it, checked against the model (an unknown value reference, one
 *    of another type, a variable that may not be set in the current state, a non-finite Real:
 *    fmi2Error, and nothing of that call is applied). fmi2DoStep calls into Python once, handing
 *    over the values set since the last call and taking back the computed ones; a get of a
 *    computed value after values were set (a direct feedthrough, or initialization mode) first
 *    brings it up to date, in one call as well. Strings go to the slave call by call.
 *  - Logging: every message reaches the host's logger as the argument of a "%s" format; fmOK
 *    messages only with debug logging on and their category (or logAll) enabled.
 *  - FMU states: the slave's state object, with the instance's state-machine state and time;
 *    serialized states framed (Frame) with a magic, the GUID's hash, the length and a checksum,
 *    so that truncated, foreign or garbage bytes are refused with fmi2Error. A state passed in to
 *    be overwritten (allowed by FMI 2.0) has its previous content freed first.
 *  - A Python exception in the slave is fmi2Error with its text in the log.
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "front_end.h"
#include "model_table.h"
#include "python_runtime.h"
#include "slave_bridge.h"

/* --- the co-simulation state machine (FMI 2.0 section 4.2.4) -------------------------------- */
typedef enum { INSTANTIATED, INITIALIZATION, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR, FATAL } Phase;

static const char *const PHASE_NAMES[] = {"instantiated", "initialization mode", "step complete",
                                          "step failed", "terminated", "error", "fatal"};

#define IN(phase) (1u << (phase))
#define ANY_BUT_FATAL (IN(INSTANTIATED) | IN(INITIALIZATION) | IN(STEP_COMPLETE) | IN(STEP_FAILED) | \
                       IN(TERMINATED) | IN(ERROR))
#define READABLE (IN(INITIALIZATION) | IN(STEP_COMPLETE) | IN(STEP_FAILED) | IN(TERMINATED) | IN(ERROR))
#define SETTABLE (IN(INSTANTIATED) | IN(INITIALIZATION) | IN(STEP_COMPLETE))
#define STATUS_QUERIES (IN(STEP_COMPLETE) | IN(STEP_FAILED) | IN(TERMINATED))

/* Call: the calls of the table, in front_end.h (the FMI 3.0 face names them its own way). */

/* Each call's name and the states it is allowed in. */
static const struct {
    const char *name;
    unsigned phases;
} CALLS[N_CALLS] = {
    [SET_DEBUG_LOGGING] = {"fmi2SetDebugLogging", ANY_BUT_FATAL},
    [SETUP_EXPERIMENT] = {"fmi2SetupExperiment", IN(INSTANTIATED)},
    [ENTER_INITIALIZATION] = {"fmi2EnterInitializationMode", IN(INSTANTIATED)},
    [EXIT_INITIALIZATION] = {"fmi2ExitInitializationMode", IN(INITIALIZATION)},
    [TERMINATE] = {"fmi2Terminate", IN(STEP_COMPLETE) | IN(STEP_FAILED)},
    [RESET] = {"fmi2Reset", ANY_BUT_FATAL},
    [CANCEL_STEP] = {"fmi2CancelStep", 0}, /* fmi2DoStep never runs asynchronously here */
    [GET_REAL] = {"fmi2GetReal", READABLE},
    [GET_INTEGER] = {"fmi2GetInteger", READABLE},
    [GET_BOOLEAN] = {"fmi2GetBoolean", READABLE},
    [GET_STRING] = {"fmi2GetString", READABLE},
    [SET_REAL] = {"fmi2SetReal", SETTABLE},
    [SET_INTEGER] = {"fmi2SetInteger", SETTABLE},
    [SET_BOOLEAN] = {"fmi2SetBoolean", SETTABLE},
    [SET_STRING] = {"fmi2SetString", SETTABLE},
    [GET_STATE] = {"fmi2GetFMUstate", ANY_BUT_FATAL},
    [SET_STATE] = {"fmi2SetFMUstate", ANY_BUT_FATAL},
    [FREE_STATE] = {"fmi2FreeFMUstate", ANY_BUT_FATAL},
    [SERIALIZED_SIZE] = {"fmi2SerializedFMUstateSize", ANY_BUT_FATAL},
    [SERIALIZE] = {"fmi2SerializeFMUstate", ANY_BUT_FATAL},
    [DESERIALIZE] = {"fmi2DeSerializeFMUstate", ANY_BUT_FATAL},
    [DO_STEP] = {"fmi2DoStep", IN(STEP_COMPLETE)},
    [DIRECTIONAL_DERIVATIVE] = {"fmi2GetDirectionalDerivative", READABLE},
    [SET_INPUT_DERIVATIVES] = {"fmi2SetRealInputDerivatives", IN(INITIALIZATION) | IN(STEP_COMPLETE)},
    [GET_OUTPUT_DERIVATIVES] = {"fmi2GetRealOutputDerivatives", READABLE},
    [GET_STATUS] = {"fmi2GetStatus", STATUS_QUERIES},
    [GET_REAL_STATUS] = {"fmi2GetRealStatus", STATUS_QUERIES},
    [GET_INTEGER_STATUS] = {"fmi2GetIntegerStatus", STATUS_QUERIES},
    [GET_BOOLEAN_STATUS] = {"fmi2GetBooleanStatus", STATUS_QUERIES},
    [GET_STRING_STATUS] = {"fmi2GetStringStatus", STATUS_QUERIES},
};

/* --- instances ------------------------------------------------------------------------------ */
typedef struct {
    Slave slave;                /* the Python slave object */
    fmi2CallbackFunctions host; /* the importer's callbacks */
    char *name;
    Phase phase;
    int debug_logging;
    int *category_on; /* per declared category; all off means every category */
    int any_category;
    Model model;
    Values values;    /* every variable's current value */
    int stale;        /* the computed values must be brought up to date before a get */
    unsigned long long guid_hash;
    double time; /* the communication point the next fmi2DoStep must start from */
    double last_successful_time; /* the end of the last step taken (fmi2LastSuccessfulTime) */
    int logged_error; /* the slave logged a message of status fmi2Error or worse */
    struct State *states; /* the live FMU states this instance made */
    const Face *face; /* how the messages name calls and states (NULL: FMI 2.0's names) */
} Instance;

typedef struct State {
    Instance *owner;
    Phase phase;
    double time;
    PyObject *inner; /* the slave's state object; NULL while empty */
    struct State *next;
} State;

static void host_log(const Instance *in, fmi2Status status, const char *category,
                     const char *format, ...) {
    if (!in->host.logger) return;
    char text[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    in->host.logger(in->host.componentEnvironment, in->name, status, category, "%s", text);
}

static int category_enabled(const Instance *in, const char *category) {
    if (!in->any_category) return 1;
    for (size_t i = 0; i < in->model.n_categories; ++i) {
        if (!in->category_on[i]) continue;
        if (strcmp(in->model.categories[i], "logAll") == 0) return 1;
        if (category && strcmp(in->model.categories[i], category) == 0) return 1;
    }
    return 0;
}

/* The slave's log messages (the sink of slave_bridge.c). */
static void relay_log(void *context, int status, const char *category, const char *message) {
    Instance *in = (Instance *)context;
    if (status >= fmi2Error) in->logged_error = 1;
    if (!in->host.logger) return;
    if (status == fmi2OK && !(in->debug_logging && category_enabled(in, category))) return;
    in->host.logger(in->host.componentEnvironment, in->name, (fmi2Status)status,
                    category ? category : "", "%s", message ? message : "");
}

static const char *call_name(const Instance *in, Call call) {
    return in->face ? in->face->calls[call] : CALLS[call].name;
}

static fmi2Status refuse_named(Instance *in, const char *call, const char *why) {
    host_log(in, fmi2Error, "logStatusError", "%s refused in state '%s': %s", call,
             in->face ? in->face->phases[in->phase] : PHASE_NAMES[in->phase], why);
    if (in->phase != FATAL) in->phase = ERROR;
    return fmi2Error;
}

static fmi2Status refuse(Instance *in, Call call, const char *format, ...) {
    char why[2048];
    va_list args;
    va_start(args, format);
    vsnprintf(why, sizeof why, format, args);
    va_end(args);
    return refuse_named(in, call_name(in, call), why);
}

/* The status of a call into the slave moves the instance to error or fatal. */
static fmi2Status after(Instance *in, fmi2Status status) {
    if (status == fmi2Fatal) in->phase = FATAL;
    else if (status == fmi2Error && in->phase != FATAL) in->phase = ERROR;
    return status;
}

/* A call into the slave: fmi2OK, or fmi2Error when it raised (the bridge logged why). */
static fmi2Status called(Instance *in, int ok) { return after(in, ok ? fmi2OK : fmi2Error); }

static int allowed(Instance *in, Call call) {
    if (CALLS[call].phases & IN(in->phase)) return 1;
    refuse(in, call, "not allowed in this state (%s)",
           in->face ? in->face->state_machine : "FMI 2.0 section 4.2.4");
    return 0;
}

#define INSTANCE(c, call)                                                                    \
    Instance *in = (Instance *)(c);                                                          \
    if (!in) return fmi2Error;                                                               \
    if (!allowed(in, call)) return fmi2Error

/* Why the variable may not be set now, or NULL. */
static const char *not_settable(const Instance *in, const Variable *v) {
    if (v->variability == 'c') return "a constant cannot be set";
    if (v->causality == 'o') return "an output cannot be set";
    if (v->causality == 'c') return "a calculated parameter cannot be set";
    if (v->causality == 'x') return "the independent variable cannot be set";
    if (in->phase == STEP_COMPLETE && v->causality != 'i' &&
        !(v->causality == 'p' && v->variability == 't'))
        return "after initialization only inputs and tunable parameters can be set";
    return NULL;
}

/* Every value reference of a get (setting = 0) or set call, before anything is applied; the
 * variables into found[] (may be NULL). */
static int check_references(Instance *in, Call call, int type, const fmi2ValueReference vr[],
                            size_t nvr, int setting, const Variable *found[]) {
    if (nvr > 0 && !vr) {
        refuse(in, call, "nvr = %zu but vr is NULL", nvr);
        return 0;
    }
    for (size_t i = 0; i < nvr; ++i) {
        const Variable *other;
        const Variable *v = model_find(&in->model, type, vr[i], &other);
        if (!v && other)
            refuse(in, call, "value reference %u is the %s variable '%s', not a %s", vr[i],
                   type_name(other->type), other->name, type_name(type));
        else if (!v)
            refuse(in, call, "value reference %u is not a %s variable of this FMU", vr[i],
                   type_name(type));
        const char *why = v && setting ? not_settable(in, v) : NULL;
        if (why) refuse(in, call, "'%s' (value reference %u): %s", v->name, vr[i], why);
        if (!v || why) return 0;
        if (found) found[i] = v;
    }
    return 1;
}

static unsigned long long fnv1a(const void *data, size_t n, unsigned long long h) {
    const unsigned char *p = data;
    for (size_t i = 0; i < n; ++i) {
        h ^= p[i];
        h *= 1099511628211ULL;
    }
    return h;
}

#define FNV_OFFSET 14695981039346656037ULL

static void free_instance(Instance *in) {
    values_free(&in->values);
    model_free(&in->model);
    free(in->category_on);
    free(in->name);
    free(in);
}

static char *path_from_uri(const char *uri) {
    const char *p = uri;
    if (!p) return NULL;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
#ifdef _WIN32
    if (p[0] == '/' && isalpha((unsigned char)p[1]) && p[2] == ':') ++p; /* file:///C:/... */
#endif
    size_t n = strlen(p);
    char *out = malloc(n + 1), *o = out;
    if (!out) return NULL;
    for (size_t i = 0; i < n; ++i) { /* percent-decoding */
        if (p[i] == '%' && i + 2 < n && isxdigit((unsigned char)p[i + 1]) &&
            isxdigit((unsigned char)p[i + 2])) {
            char hex[3] = {p[i + 1], p[i + 2], 0};
            *o++ = (char)strtol(hex, NULL, 16);
            i += 2;
        } else {
            *o++ = p[i];
        }
    }
    *o = 0;
    while (o > out && o[-1] == '/') *--o = 0;
    return out;
}

/* --- the values' exchange with the slave ---------------------------------------------------- */
/* Hand the values set to the slave before a life-cycle call or a state is taken. */
static int sync_values(Instance *in) {
    int ok = slave_sync(&in->slave, &in->values);
    in->stale = !ok;
    return ok;
}

static int flush(Instance *in) { return values_n_dirty(&in->values) == 0 || sync_values(in); }

/* Whether the computed value of v may be out of date: in initialization mode, when anything
 * was set since the last exchange (the initial unknowns follow the knowns); after it, when a
 * known its ModelStructure dependencies list was set since (a direct feedthrough), or anything
 * for an output that lists none (FMI 2.0: it depends on every known) or a variable that is no
 * output. */
static int out_of_date(const Instance *in, const Variable *v) {
    if (!model_computes(v)) return 0;
    if (in->stale) return 1;
    if (values_n_dirty(&in->values) == 0) return 0;
    if (in->phase == INITIALIZATION || v->causality != 'o' || v->all_knowns) return 1;
    for (size_t k = 0; k < v->n_deps; ++k) {
        const Variable *known = &in->model.vars[v->deps[k]];
        if (known->type != TYPE_STRING && in->values.is_dirty[known->type][known->slot]) return 1;
    }
    return 0;
}

/* Before a get of a computed value that is out of date: bring the computed values up to date,
 * in one exchange with the slave. */
static int refresh(Instance *in) {
    return (!in->stale && values_n_dirty(&in->values) == 0) || sync_values(in);
}

/* A new or renewed slave: bind the values and take them all. */
static int bind_values(Instance *in) {
    in->stale = 0;
    values_clear_dirty(&in->values);
    return slave_bind(&in->slave, &in->model) && slave_pull_all(&in->slave, &in->values);
}

/* --- instantiation -------------------------------------------------------------------------- */
/* Log category of the message that names the Python runtime in use (declared by the glue). */
#define RUNTIME_CATEGORY "logRuntime"

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

static fmi2Component instantiate_refused(const fmi2CallbackFunctions *functions, const char *name,
                                         const char *why) {
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          "fmi2Instantiate refused: %s", why);
    return NULL;
}

/* The instance's model table, GUID check and log settings; NULL (reported) on failure. */
static Instance *new_instance(const char *name, fmi2String guid, const char *resources,
                              const fmi2CallbackFunctions *functions, fmi2Boolean loggingOn) {
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->name = strdup(name);
    in->host = *functions;
    model_load(&in->model, resources);
    in->category_on = calloc(in->model.n_categories + 1, sizeof *in->category_on);
    const char *why = !in->name || !in->category_on ? "out of memory"
                      : !in->model.loaded ? "resources/fmi2_variables.txt is missing or unreadable"
                      : !in->model.slave_module[0] ? "resources/fmi2_variables.txt names no slave"
                      : !values_init(&in->values, &in->model) ? "out of memory"
                      : NULL;
    if (why) {
        instantiate_refused(functions, name, why);
        free_instance(in);
        return NULL;
    }
    if (in->model.guid[0] && (!guid || strcmp(guid, in->model.guid))) {
        host_log(in, fmi2Error, "logStatusError",
                 "fmi2Instantiate refused: GUID '%s' is not this FMU's '%s'",
                 guid ? guid : "(null)", in->model.guid);
        free_instance(in);
        return NULL;
    }
    in->guid_hash = fnv1a(in->model.guid, strlen(in->model.guid), FNV_OFFSET);
    in->debug_logging = loggingOn ? 1 : 0;
    return in;
}

/* Start Python if need be, create the slave and take its values; 0 (reported) on failure. */
static int start_slave(Instance *in, const char *resources, fmi2Boolean visible) {
    const char *runtime = NULL;
    if (!python_runtime_start(resources, &runtime)) {
        host_log(in, fmi2Error, "logStatusError", "%s", runtime);
        return 0;
    }
    if (in->debug_logging && category_enabled(in, RUNTIME_CATEGORY))
        host_log(in, fmi2OK, RUNTIME_CATEGORY, "%s", runtime);
    Slave *s = &in->slave;
    s->sink = relay_log;
    s->context = in;
    s->visible = visible ? 1 : 0;
    snprintf(s->instance_name, sizeof s->instance_name, "%s", in->name);
    snprintf(s->resources, sizeof s->resources, "%s", resources);
    if (slave_create(s, in->model.slave_module, in->model.slave_class) && bind_values(in)) return 1;
    slave_destroy(s);
    return 0;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
    if (fmuType != fmi2CoSimulation)
        return instantiate_refused(functions, name, "this FMU supports co-simulation only");
    const char *missing = !functions ? "the callback functions are NULL"
                          : !functions->allocateMemory || !functions->freeMemory
                              ? "allocateMemory or freeMemory is NULL"
                          : !fmuResourceLocation ? "fmuResourceLocation is NULL" : NULL;
    if (missing) return instantiate_refused(functions, name, missing);
    char *resources = path_from_uri(fmuResourceLocation);
    if (!resources) return instantiate_refused(functions, name, "out of memory");
    Instance *in = new_instance(name, fmuGUID, resources, functions, loggingOn);
    if (in && !start_slave(in, resources, visible)) free_instance(in), in = NULL;
    free(resources);
    if (in) in->phase = INSTANTIATED;
    return in;
}

static void drop_state(Instance *in, State *s) {
    for (State **p = &in->states; *p; p = &(*p)->next)
        if (*p == s) {
            *p = s->next;
            break;
        }
    free(s);
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *in = (Instance *)c;
    if (!in) return;
    while (in->states) {
        slave_free_state(in->states->inner);
        drop_state(in, in->states);
    }
    slave_destroy(&in->slave);
    free_instance(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    INSTANCE(c, SET_DEBUG_LOGGING);
    if (nCategories > 0 && !categories) return refuse(in, SET_DEBUG_LOGGING, "categories is NULL");
    int *on = calloc(in->model.n_categories + 1, sizeof *on);
    if (!on) return fmi2Error;
    for (size_t k = 0; k < nCategories; ++k) {
        size_t i = 0;
        while (i < in->model.n_categories &&
               !(categories[k] && strcmp(categories[k], in->model.categories[i]) == 0))
            ++i;
        if (i == in->model.n_categories) {
            free(on);
            return refuse(in, SET_DEBUG_LOGGING, "log category '%s' is not declared",
                          categories[k] ? categories[k] : "(null)");
        }
        on[i] = 1;
    }
    free(in->category_on);
    in->category_on = on;
    in->any_category = nCategories > 0;
    in->debug_logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* --- the life cycle --------------------------------------------------------------------------- */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    INSTANCE(c, SETUP_EXPERIMENT);
    if (!isfinite(startTime))
        return refuse(in, SETUP_EXPERIMENT, "startTime %g s is not finite", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return refuse(in, SETUP_EXPERIMENT, "stopTime %g s is before startTime %g s", stopTime,
                      startTime);
    if (toleranceDefined && !(isfinite(tolerance) && tolerance > 0.0))
        return refuse(in, SETUP_EXPERIMENT, "tolerance %g is not a finite number > 0", tolerance);
    fmi2Status status = called(in, slave_setup_experiment(&in->slave, startTime, stopTimeDefined,
                                                          stopTime, toleranceDefined, tolerance));
    if (status <= fmi2Warning) in->time = in->last_successful_time = startTime;
    return status;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    INSTANCE(c, ENTER_INITIALIZATION);
    fmi2Status status = called(in, flush(in) && slave_call(&in->slave, "enter_initialization_mode"));
    if (status <= fmi2Warning) {
        in->phase = INITIALIZATION;
        in->stale = 1; /* the initial unknowns follow the knowns from now on */
    }
    return status;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    INSTANCE(c, EXIT_INITIALIZATION);
    in->logged_error = 0;
    int ok = flush(in) && slave_call(&in->slave, "exit_initialization_mode") &&
             slave_pull_computed(&in->slave, &in->values);
    fmi2Status status = ok ? fmi2OK : fmi2Error;
    /* A slave whose initialization failed logs an error and returns: fmi2Error to the importer. */
    if (status <= fmi2Warning && in->logged_error) status = fmi2Error;
    status = after(in, status);
    if (status <= fmi2Warning) {
        in->phase = STEP_COMPLETE;
        in->stale = 0;
    }
    return status;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    INSTANCE(c, TERMINATE);
    fmi2Status status = called(in, flush(in) && slave_call(&in->slave, "terminate"));
    if (status <= fmi2Warning) in->phase = TERMINATED;
    return status;
}

fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE(c, RESET);
    /* a new slave, as instantiated, with its start values */
    fmi2Status status = called(in, slave_renew(&in->slave) && bind_values(in));
    if (status <= fmi2Warning) {
        in->phase = INSTANTIATED;
        in->time = in->last_successful_time = 0.0;
    }
    return status;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    INSTANCE(c, CANCEL_STEP);
    return fmi2Error;
}

/* --- values ------------------------------------------------------------------------------------ */
/* The variables of a get or set call, checked: at most this many at once on the stack. */
#define MAX_ON_STACK 256

static fmi2Status get_values(fmi2Component c, Call call, int type, const fmi2ValueReference vr[],
                             size_t nvr, void *value) {
    INSTANCE(c, call);
    const Variable *stack[MAX_ON_STACK], **found = nvr <= MAX_ON_STACK ? stack : malloc(nvr * sizeof *found);
    if (!found) return fmi2Error;
    int ok = check_references(in, call, type, vr, nvr, 0, found);
    if (ok && nvr > 0 && !value) ok = (refuse(in, call, "nvr = %zu but value is NULL", nvr), 0);
    int stale = 0;
    for (size_t i = 0; ok && i < nvr && !stale; ++i) stale = out_of_date(in, found[i]);
    fmi2Status status = ok ? (stale ? called(in, refresh(in)) : fmi2OK) : fmi2Error;
    for (size_t i = 0; status <= fmi2Warning && i < nvr; ++i) {
        size_t slot = found[i]->slot;
        if (type == TYPE_REAL) ((fmi2Real *)value)[i] = in->values.reals[slot];
        else if (type == TYPE_INTEGER) ((fmi2Integer *)value)[i] = in->values.integers[slot];
        else ((fmi2Boolean *)value)[i] = in->values.booleans[slot];
    }
    if (found != stack) free(found);
    return status;
}

static fmi2Status set_values(fmi2Component c, Call call, int type, const fmi2ValueReference vr[],
                             size_t nvr, const void *value) {
    INSTANCE(c, call);
    const Variable *stack[MAX_ON_STACK], **found = nvr <= MAX_ON_STACK ? stack : malloc(nvr * sizeof *found);
    if (!found) return fmi2Error;
    int ok = check_references(in, call, type, vr, nvr, 1, found);
    if (ok && nvr > 0 && !value) ok = (refuse(in, call, "nvr = %zu but value is NULL", nvr), 0);
    for (size_t i = 0; ok && type == TYPE_REAL && i < nvr; ++i) {
        double x = ((const fmi2Real *)value)[i];
        if (!isfinite(x))
            ok = (refuse(in, call, "'%s' (value reference %u) = %g: the value must be finite",
                         found[i]->name, vr[i], x), 0);
    }
    for (size_t i = 0; ok && i < nvr; ++i) values_set(&in->values, type, found[i]->slot, value, i);
    if (found != stack) free(found);
    return ok ? fmi2OK : fmi2Error;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values(c, GET_REAL, TYPE_REAL, vr, nvr, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    return get_values(c, GET_INTEGER, TYPE_INTEGER, vr, nvr, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    return get_values(c, GET_BOOLEAN, TYPE_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    return set_values(c, SET_REAL, TYPE_REAL, vr, nvr, value);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    return set_values(c, SET_INTEGER, TYPE_INTEGER, vr, nvr, value);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    return set_values(c, SET_BOOLEAN, TYPE_BOOLEAN, vr, nvr, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    INSTANCE(c, GET_STRING);
    if (!check_references(in, GET_STRING, TYPE_STRING, vr, nvr, 0, NULL)) return fmi2Error;
    if (nvr > 0 && !value) return refuse(in, GET_STRING, "nvr = %zu but value is NULL", nvr);
    return called(in, nvr == 0 || slave_get_strings(&in->slave, vr, nvr, value));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    INSTANCE(c, SET_STRING);
    if (!check_references(in, SET_STRING, TYPE_STRING, vr, nvr, 1, NULL)) return fmi2Error;
    if (nvr > 0 && !value) return refuse(in, SET_STRING, "nvr = %zu but value is NULL", nvr);
    for (size_t i = 0; i < nvr; ++i)
        if (!value[i]) return refuse(in, SET_STRING, "value[%zu] is NULL", i);
    return called(in, nvr == 0 || slave_set_strings(&in->slave, vr, nvr, value));
}

/* --- FMU states ------------------------------------------------------------------------------ */
/* A handle is looked up among the instance's live states, never dereferenced blindly. */
static State *own_state(Instance *in, fmi2FMUstate handle, Call call) {
    for (State *s = in->states; s; s = s->next)
        if ((fmi2FMUstate)s == handle) return s;
    refuse(in, call, "the FMU state %p was not made by this instance (or was freed)", handle);
    return NULL;
}

static State *filled_state(Instance *in, fmi2FMUstate handle, Call call) {
    State *s = own_state(in, handle, call);
    if (s && !s->inner) {
        refuse(in, call, "the FMU state %p is empty: the call that was to fill it failed", handle);
        return NULL;
    }
    return s;
}

static State *new_state(Instance *in) {
    State *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    s->owner = in;
    s->next = in->states;
    in->states = s;
    return s;
}

/* The state a call is to fill: a new one, or (FMI 2.0 section 2.1.8) one made before, whose
 * old content is freed first. NULL, refused, for a handle not of this instance. */
static State *state_to_fill(Instance *in, fmi2FMUstate handle, Call call) {
    if (!handle) return new_state(in);
    State *s = own_state(in, handle, call);
    if (s) slave_free_state(s->inner);
    if (s) s->inner = NULL;
    return s;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    INSTANCE(c, GET_STATE);
    if (!state) return refuse(in, GET_STATE, "FMUstate is NULL");
    State *s = state_to_fill(in, *state, GET_STATE);
    if (!s) return fmi2Error;
    /* the state holds the values set so far */
    fmi2Status status = called(in, flush(in) && slave_get_state(&in->slave, &s->inner));
    if (status > fmi2Warning) {
        if (!*state) drop_state(in, s);
        return status;
    }
    s->phase = in->phase;
    s->time = in->time;
    *state = s;
    return status;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    INSTANCE(c, SET_STATE);
    State *s = filled_state(in, state, SET_STATE);
    if (!s) return fmi2Error;
    Phase before = in->phase;
    /* A state the slave refuses leaves the instance as it was, values set included. */
    int ok = slave_set_state(&in->slave, s->inner);
    if (ok) {
        in->phase = s->phase;
        values_clear_dirty(&in->values); /* the restored state replaces what was set */
        ok = slave_pull_all(&in->slave, &in->values);
        if (!ok) in->phase = before;
    }
    if (ok) {
        in->time = s->time;
        in->stale = s->phase == INITIALIZATION;
    }
    return called(in, ok);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    INSTANCE(c, FREE_STATE);
    if (!state || !*state) return fmi2OK; /* nothing to free */
    State *s = own_state(in, *state, FREE_STATE);
    if (!s) return fmi2Error;
    slave_free_state(s->inner);
    drop_state(in, s);
    *state = NULL;
    return fmi2OK;
}

/* A serialized state: Frame, then the slave's bytes (length of them), then an FNV-1a checksum
 * of everything before it; integers in the machine's byte order. */
typedef struct {
    uint64_t magic;     /* FRAME_MAGIC */
    uint64_t guid_hash; /* of the FMU whose state it is */
    uint64_t phase;     /* the instance's state-machine state */
    double time;        /* its communication point */
    uint64_t length;    /* of the slave's bytes that follow */
} Frame;

#define FRAME_MAGIC 0x32544154534d4650ULL /* "PFMSTAT2" */
#define FRAME_SIZE(n) (sizeof(Frame) + (n) + sizeof(uint64_t))

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    INSTANCE(c, SERIALIZED_SIZE);
    State *s = filled_state(in, state, SERIALIZED_SIZE);
    if (!s) return fmi2Error;
    if (!size) return refuse(in, SERIALIZED_SIZE, "size is NULL");
    size_t n = 0;
    fmi2Status status = called(in, slave_serialize(&in->slave, s->inner, NULL, &n));
    if (status <= fmi2Warning) *size = FRAME_SIZE(n);
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    INSTANCE(c, SERIALIZE);
    State *s = filled_state(in, state, SERIALIZE);
    if (!s) return fmi2Error;
    size_t n = 0;
    fmi2Status status = called(in, slave_serialize(&in->slave, s->inner, NULL, &n));
    if (status > fmi2Warning) return status;
    if (!bytes || size != FRAME_SIZE(n))
        return refuse(in, SERIALIZE, "the buffer holds %zu bytes, fmi2SerializedFMUstateSize "
                      "said %zu", size, FRAME_SIZE(n));
    status = called(in, slave_serialize(&in->slave, s->inner, bytes + sizeof(Frame), &n));
    if (status > fmi2Warning) return status;
    Frame frame = {FRAME_MAGIC, in->guid_hash, (uint64_t)s->phase, s->time, (uint64_t)n};
    memcpy(bytes, &frame, sizeof frame);
    uint64_t checksum = fnv1a(bytes, sizeof(Frame) + n, FNV_OFFSET);
    memcpy(bytes + sizeof(Frame) + n, &checksum, sizeof checksum);
    return status;
}

/* Why these bytes are not a serialized state of this instance's FMU, or NULL. */
static const char *frame_problem(const Instance *in, const fmi2Byte bytes[], size_t size,
                                 Frame *frame) {
    if (!bytes || size < FRAME_SIZE(0)) return "too few bytes for a serialized state of this FMU";
    memcpy(frame, bytes, sizeof *frame);
    if (frame->magic != FRAME_MAGIC) return "the bytes are not a serialized state of this front end";
    if (frame->guid_hash != in->guid_hash) return "the bytes are the state of another FMU (GUID differs)";
    if (frame->length != size - FRAME_SIZE(0) || frame->phase > (uint64_t)ERROR)
        return "the bytes are truncated or damaged (their length does not match)";
    uint64_t checksum;
    memcpy(&checksum, bytes + sizeof(Frame) + frame->length, sizeof checksum);
    if (checksum != fnv1a(bytes, sizeof(Frame) + frame->length, FNV_OFFSET))
        return "the bytes are damaged (checksum mismatch)";
    return NULL;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *state) {
    INSTANCE(c, DESERIALIZE);
    if (!state) return refuse(in, DESERIALIZE, "FMUstate is NULL");
    Frame frame;
    const char *problem = frame_problem(in, serializedState, size, &frame);
    if (problem) return refuse(in, DESERIALIZE, "%s (%zu bytes)", problem, size);
    if (*state && !own_state(in, *state, DESERIALIZE)) return fmi2Error;
    /* decoded first: bytes the slave refuses leave a state passed in to be overwritten as it was */
    PyObject *inner = NULL;
    fmi2Status status = called(in, slave_deserialize(&in->slave, serializedState + sizeof(Frame),
                                                     (size_t)frame.length, &inner));
    if (status > fmi2Warning) return status;
    State *s = state_to_fill(in, *state, DESERIALIZE);
    if (!s) {
        slave_free_state(inner);
        return fmi2Error;
    }
    s->inner = inner;
    s->phase = (Phase)frame.phase;
    s->time = frame.time;
    *state = s;
    return status;
}

/* --- stepping, derivatives and status -------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    INSTANCE(c, DO_STEP);
    double t = currentCommunicationPoint, h = communicationStepSize;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!(isfinite(h) && h > 0.0))
        return refuse(in, DO_STEP, "communicationStepSize %.17g s must be finite and > 0", h);
    if (!(isfinite(t) && fabs(t - in->time) <= 1e-9 * fmax(1.0, fabs(in->time))))
        return refuse(in, DO_STEP, "currentCommunicationPoint %.17g s is not the FMU's time %.17g s",
                      t, in->time);
    int raised = 0;
    int taken = slave_step(&in->slave, &in->values, t, h, &raised);
    in->stale = raised;
    /* A step the slave refused is fmi2Discard, as with pythonfmu. */
    fmi2Status status = after(in, taken ? fmi2OK : raised ? fmi2Error : fmi2Discard);
    if (status == fmi2Discard) in->phase = STEP_FAILED;
    else if (status <= fmi2Warning) in->time = in->last_successful_time = t + h;
    return status;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown[],
                                        size_t nUnknown, const fmi2ValueReference vKnown[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    INSTANCE(c, DIRECTIONAL_DERIVATIVE);
    (void)vUnknown, (void)nUnknown, (void)vKnown, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    return refuse(in, DIRECTIONAL_DERIVATIVE, "providesDirectionalDerivative is false for this FMU");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    INSTANCE(c, SET_INPUT_DERIVATIVES);
    (void)vr, (void)nvr, (void)order, (void)value;
    return refuse(in, SET_INPUT_DERIVATIVES, "canInterpolateInputs is false for this FMU");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    INSTANCE(c, GET_OUTPUT_DERIVATIVES);
    (void)vr, (void)nvr, (void)order, (void)value;
    return refuse(in, GET_OUTPUT_DERIVATIVES, "maxOutputDerivativeOrder is 0 for this FMU");
}

/* fmi2Get*Status (FMI 2.0 section 4.2.3): fmi2DoStep never runs asynchronously here, so only
 * fmi2LastSuccessfulTime and fmi2Terminated have an answer; other kinds get fmi2Discard. */
static fmi2Status no_status(Instance *in, Call call, fmi2StatusKind kind) {
    host_log(in, fmi2Discard, "logStatusDiscard", "%s: status kind %d is not provided",
             call_name(in, call), (int)kind);
    return fmi2Discard;
}

#define STATUS_QUERY(call)                                                                   \
    INSTANCE(c, call);                                                                       \
    if (!value) return refuse(in, call, "value is NULL")

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    STATUS_QUERY(GET_STATUS);
    return no_status(in, GET_STATUS, s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    STATUS_QUERY(GET_REAL_STATUS);
    if (s != fmi2LastSuccessfulTime) return no_status(in, GET_REAL_STATUS, s);
    *value = in->last_successful_time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    STATUS_QUERY(GET_INTEGER_STATUS);
    return no_status(in, GET_INTEGER_STATUS, s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    STATUS_QUERY(GET_BOOLEAN_STATUS);
    if (s != fmi2Terminated) return no_status(in, GET_BOOLEAN_STATUS, s);
    *value = fmi2False; /* the slaves never ask to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    STATUS_QUERY(GET_STRING_STATUS);
    return no_status(in, GET_STRING_STATUS, s);
}

/* --- what the FMI 3.0 face uses (front_end.h) ------------------------------------------------ */
void front_end_set_face(void *instance, const Face *face) { ((Instance *)instance)->face = face; }

int front_end_refuse(void *instance, const char *call, const char *why) {
    return instance ? refuse_named((Instance *)instance, call, why) : fmi2Error;
}

double front_end_last_successful_time(const void *instance) {
    return ((const Instance *)instance)->last_successful_time;
}

void *front_end_environment(const void *instance) {
    return ((const Instance *)instance)->host.componentEnvironment;
}

const Variable *front_end_variable(const void *instance, int type, unsigned vr) {
    const Variable *other;
    return model_find(&((const Instance *)instance)->model, type, vr, &other);
}

const Model *front_end_model(const void *instance) { return &((const Instance *)instance)->model; }
