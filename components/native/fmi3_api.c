/*
 * FMI 3.0 co-simulation functions of an FMU whose model is a pythonfmu slave in Python: a second
 * face of the front end of fmi2_api.c, in the same binary.
 *
 * Every call is made through the FMI 2.0 face's functions, so that the state table, the checks
 * of the values, the FMU states and their serialization have one owner (fmi2_api.c); this face
 * names the calls and states as FMI 3.0 does (front_end.h) and translates what differs:
 *
 *  - fmi3InstantiateCoSimulation: the instantiation token is the model table's GUID; event mode,
 *    early return and intermediate variables are refused (the description declares hasEventMode,
 *    canReturnEarlyAfterIntermediateUpdate and providesIntermediateUpdate false). The host's
 *    fmi3LogMessageCallback receives every message.
 *  - fmi3EnterInitializationMode is fmi2SetupExperiment and fmi2EnterInitializationMode.
 *  - fmi3DoStep is fmi2DoStep; its four outputs are always set (no event handling, no
 *    termination, no early return, the end of the last step taken).
 *  - Float64, Int32, Boolean (bool, not int) and String values; an Enumeration is an Int64 in
 *    FMI 3.0, held as the model's Integer. The independent variable `time`, which the slave does
 *    not have, is served here from the communication point.
 *  - Every function of fmi3Functions.h is exported; those of capabilities the description does
 *    not declare (model exchange, scheduled execution, clocks, event mode, configuration mode,
 *    derivatives, variable dependencies, types the model has none of) return fmi3Error with a
 *    message naming the function and the capability, and never abort.
 */
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"
#include "front_end.h"
#include "model_table.h"

static const Face FMI3 = {
    .calls = {
        [SET_DEBUG_LOGGING] = "fmi3SetDebugLogging",
        [SETUP_EXPERIMENT] = "fmi3EnterInitializationMode",
        [ENTER_INITIALIZATION] = "fmi3EnterInitializationMode",
        [EXIT_INITIALIZATION] = "fmi3ExitInitializationMode",
        [TERMINATE] = "fmi3Terminate",
        [RESET] = "fmi3Reset",
        [CANCEL_STEP] = "fmi3CancelStep",
        [GET_REAL] = "fmi3GetFloat64",
        [GET_INTEGER] = "fmi3GetInt32",
        [GET_BOOLEAN] = "fmi3GetBoolean",
        [GET_STRING] = "fmi3GetString",
        [SET_REAL] = "fmi3SetFloat64",
        [SET_INTEGER] = "fmi3SetInt32",
        [SET_BOOLEAN] = "fmi3SetBoolean",
        [SET_STRING] = "fmi3SetString",
        [GET_STATE] = "fmi3GetFMUState",
        [SET_STATE] = "fmi3SetFMUState",
        [FREE_STATE] = "fmi3FreeFMUState",
        [SERIALIZED_SIZE] = "fmi3SerializedFMUStateSize",
        [SERIALIZE] = "fmi3SerializeFMUState",
        [DESERIALIZE] = "fmi3DeserializeFMUState",
        [DO_STEP] = "fmi3DoStep",
        [DIRECTIONAL_DERIVATIVE] = "fmi3GetDirectionalDerivative",
        [SET_INPUT_DERIVATIVES] = "fmi3SetInputDerivatives",
        [GET_OUTPUT_DERIVATIVES] = "fmi3GetOutputDerivatives",
        [GET_STATUS] = "fmi3GetStatus",
        [GET_REAL_STATUS] = "fmi3GetStatus",
        [GET_INTEGER_STATUS] = "fmi3GetStatus",
        [GET_BOOLEAN_STATUS] = "fmi3GetStatus",
        [GET_STRING_STATUS] = "fmi3GetStatus",
    },
    .phases = {"Instantiated", "Initialization Mode", "Step Mode", "Step Mode (after a discarded "
               "step)", "Terminated", "error", "fatal"},
    .state_machine = "FMI 3.0 Co-Simulation state machine",
};

/* --- instances: the host's logger behind the FMI 2.0 face's -------------------------------- */
typedef struct {
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log;
} Host;

static const char INSTANTIATE_2[] = "fmi2Instantiate refused: ";

static void relay(fmi2ComponentEnvironment environment, fmi2String instance, fmi2Status status,
                  fmi2String category, fmi2String format, ...) {
    (void)instance;
    const Host *host = environment;
    if (!host || !host->log) return;
    char text[4096];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    const char *message = text;
    char renamed[4200];
    if (strncmp(text, INSTANTIATE_2, sizeof INSTANTIATE_2 - 1) == 0) {
        snprintf(renamed, sizeof renamed, "fmi3InstantiateCoSimulation refused: %s",
                 text + sizeof INSTANTIATE_2 - 1);
        message = renamed;
    }
    host->log(host->environment, (fmi3Status)status, category, message);
}

static void *no_allocation(size_t n, size_t size) { return calloc(n, size); }

static void no_free(void *p) { free(p); }

/* An instantiation refused: NULL, with the reason logged. */
static fmi3Instance refused(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log,
                            const char *call, const char *why) {
    char text[1024];
    snprintf(text, sizeof text, "%s refused: %s", call, why);
    if (log) log(environment, fmi3Error, "logStatusError", text);
    return NULL;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    static const char call[] = "fmi3InstantiateCoSimulation";
    (void)intermediateUpdate, (void)requiredIntermediateVariables; /* never called: no updates */
    if (eventModeUsed)
        return refused(instanceEnvironment, logMessage, call,
                       "eventModeUsed is true, but this FMU has no event mode (hasEventMode=false)");
    if (earlyReturnAllowed)
        return refused(instanceEnvironment, logMessage, call,
                       "earlyReturnAllowed is true, but this FMU does not return early "
                       "(canReturnEarlyAfterIntermediateUpdate=false)");
    if (nRequiredIntermediateVariables > 0)
        return refused(instanceEnvironment, logMessage, call,
                       "intermediate variables are required, but this FMU provides no "
                       "intermediate update (providesIntermediateUpdate=false)");
    if (!resourcePath)
        return refused(instanceEnvironment, logMessage, call, "resourcePath is NULL");
    Host *host = malloc(sizeof *host);
    if (!host) return refused(instanceEnvironment, logMessage, call, "out of memory");
    host->environment = instanceEnvironment;
    host->log = logMessage;
    fmi2CallbackFunctions functions = {relay, no_allocation, no_free, NULL, host};
    fmi2Component c = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken,
                                      resourcePath, &functions, visible, loggingOn);
    if (!c) {
        free(host);
        return NULL;
    }
    front_end_set_face(c, &FMI3);
    return c;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    return refused(instanceEnvironment, logMessage, "fmi3InstantiateModelExchange",
                   "this FMU supports co-simulation only (no <ModelExchange> element)");
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    return refused(instanceEnvironment, logMessage, "fmi3InstantiateScheduledExecution",
                   "this FMU supports co-simulation only (no <ScheduledExecution> element)");
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    Host *host = front_end_environment(instance);
    fmi2FreeInstance(instance);
    free(host);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    return (fmi3Status)fmi2SetDebugLogging(instance, loggingOn, nCategories, categories);
}

/* --- the life cycle ----------------------------------------------------------------------- */
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    fmi2Status status = fmi2SetupExperiment(instance, toleranceDefined, tolerance, startTime,
                                            stopTimeDefined, stopTime);
    if (status > fmi2Warning) return (fmi3Status)status;
    fmi2Status entered = fmi2EnterInitializationMode(instance);
    return (fmi3Status)(entered > status ? entered : status);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    return (fmi3Status)fmi2ExitInitializationMode(instance);
}

fmi3Status fmi3Terminate(fmi3Instance instance) { return (fmi3Status)fmi2Terminate(instance); }

fmi3Status fmi3Reset(fmi3Instance instance) { return (fmi3Status)fmi2Reset(instance); }

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    if (!instance) return fmi3Error;
    if (!eventHandlingNeeded || !terminateSimulation || !earlyReturn || !lastSuccessfulTime)
        return (fmi3Status)front_end_refuse(instance, "fmi3DoStep",
                                            "eventHandlingNeeded, terminateSimulation, earlyReturn "
                                            "or lastSuccessfulTime is NULL");
    fmi2Status status = fmi2DoStep(instance, currentCommunicationPoint, communicationStepSize,
                                   noSetFMUStatePriorToCurrentPoint);
    *eventHandlingNeeded = fmi3False; /* no event mode */
    *terminateSimulation = fmi3False; /* the slaves never ask to end the simulation */
    *earlyReturn = fmi3False;         /* no early return */
    *lastSuccessfulTime = front_end_last_successful_time(instance);
    return (fmi3Status)status;
}

/* --- values ------------------------------------------------------------------------------- */
/* Refuse a call whose variables' count and values' count differ (every variable is a scalar). */
static int counts_differ(fmi3Instance instance, const char *call, size_t nvr, size_t nvalues) {
    if (nvr == nvalues) return 0;
    char why[256];
    snprintf(why, sizeof why, "nValues = %zu but nValueReferences = %zu (every variable of this "
             "FMU is a scalar)", nvalues, nvr);
    front_end_refuse(instance, call, why);
    return 1;
}

#define SCALARS(call)                                                                        \
    if (!instance) return fmi3Error;                                                         \
    if (counts_differ(instance, call, nValueReferences, nValues)) return fmi3Error

/* Whether vr is the independent variable, which the front end serves itself. */
static int is_time(fmi3Instance instance, fmi3ValueReference vr) {
    const Model *m = front_end_model(instance);
    return m->has_independent && vr == m->independent_vr;
}

/* The value references without the independent variable's, into *others (malloc'd when any is
 * the time's; else *others is vr itself). -1 when out of memory; else the count. */
static long without_time(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         fmi3ValueReference **others) {
    size_t n = 0, times = 0;
    for (size_t i = 0; vr && i < nvr; ++i) times += is_time(instance, vr[i]);
    *others = (fmi3ValueReference *)vr;
    if (times == 0) return (long)nvr;
    *others = malloc((nvr - times + 1) * sizeof **others);
    if (!*others) return -1;
    for (size_t i = 0; i < nvr; ++i)
        if (!is_time(instance, vr[i])) (*others)[n++] = vr[i];
    return (long)n;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    SCALARS("fmi3GetFloat64");
    fmi3ValueReference *others;
    long n = without_time(instance, valueReferences, nValueReferences, &others);
    if (n < 0) return fmi3Error;
    if (others == valueReferences) /* the common case: no copy */
        return (fmi3Status)fmi2GetReal(instance, valueReferences, nValueReferences, values);
    double *got = malloc(((size_t)n + 1) * sizeof *got);
    fmi2Status status = got ? fmi2GetReal(instance, others, (size_t)n, got) : fmi2Error;
    for (size_t i = 0, k = 0; status <= fmi2Warning && i < nValueReferences; ++i)
        values[i] = is_time(instance, valueReferences[i])
                        ? front_end_last_successful_time(instance) : got[k++];
    free(got);
    free(others);
    return (fmi3Status)status;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    SCALARS("fmi3SetFloat64");
    for (size_t i = 0; valueReferences && i < nValueReferences; ++i)
        if (is_time(instance, valueReferences[i]))
            return (fmi3Status)front_end_refuse(instance, "fmi3SetFloat64",
                                                "the independent variable 'time' cannot be set");
    return (fmi3Status)fmi2SetReal(instance, valueReferences, nValueReferences, values);
}

/* Refuse Int32 access to an Enumeration, and Int64 access to anything else (FMI 3.0: an
 * Enumeration is read and written as Int64). */
static int wrong_integers(fmi3Instance instance, const char *call,
                          const fmi3ValueReference vr[], size_t nvr, int enumerations) {
    for (size_t i = 0; vr && i < nvr; ++i) {
        const Variable *v = front_end_variable(instance, TYPE_INTEGER, vr[i]);
        if (!v || v->enumeration == enumerations) continue; /* unknown: refused by the call */
        char why[1024];
        snprintf(why, sizeof why, "'%s' (value reference %u) is %s", v->name, vr[i],
                 enumerations ? "an Int32, not an Enumeration: use fmi3GetInt32/fmi3SetInt32"
                              : "an Enumeration: use fmi3GetInt64/fmi3SetInt64");
        front_end_refuse(instance, call, why);
        return 1;
    }
    return 0;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    SCALARS("fmi3GetInt32");
    if (wrong_integers(instance, "fmi3GetInt32", valueReferences, nValueReferences, 0))
        return fmi3Error;
    return (fmi3Status)fmi2GetInteger(instance, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    SCALARS("fmi3SetInt32");
    if (wrong_integers(instance, "fmi3SetInt32", valueReferences, nValueReferences, 0))
        return fmi3Error;
    return (fmi3Status)fmi2SetInteger(instance, valueReferences, nValueReferences, values);
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    SCALARS("fmi3GetInt64");
    if (wrong_integers(instance, "fmi3GetInt64", valueReferences, nValueReferences, 1))
        return fmi3Error;
    int *got = malloc((nValueReferences + 1) * sizeof *got);
    if (!got) return fmi3Error;
    fmi2Status status = fmi2GetInteger(instance, valueReferences, nValueReferences, got);
    for (size_t i = 0; status <= fmi2Warning && i < nValueReferences; ++i) values[i] = got[i];
    free(got);
    return (fmi3Status)status;
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    SCALARS("fmi3SetInt64");
    if (wrong_integers(instance, "fmi3SetInt64", valueReferences, nValueReferences, 1))
        return fmi3Error;
    if (nValueReferences > 0 && !values)
        return (fmi3Status)front_end_refuse(instance, "fmi3SetInt64", "values is NULL");
    int *narrow = malloc((nValueReferences + 1) * sizeof *narrow);
    if (!narrow) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; ++i) {
        if (values[i] < INT32_MIN || values[i] > INT32_MAX) {
            char why[256];
            snprintf(why, sizeof why, "value reference %u = %lld: not an item of its Enumeration "
                     "(outside the range of the model's integers)", valueReferences[i],
                     (long long)values[i]);
            free(narrow);
            return (fmi3Status)front_end_refuse(instance, "fmi3SetInt64", why);
        }
        narrow[i] = (int)values[i];
    }
    fmi2Status status = fmi2SetInteger(instance, valueReferences, nValueReferences, narrow);
    free(narrow);
    return (fmi3Status)status;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    SCALARS("fmi3GetBoolean");
    int *got = malloc((nValueReferences + 1) * sizeof *got);
    if (!got) return fmi3Error;
    fmi2Status status = fmi2GetBoolean(instance, valueReferences, nValueReferences, got);
    for (size_t i = 0; status <= fmi2Warning && i < nValueReferences; ++i) values[i] = got[i] != 0;
    free(got);
    return (fmi3Status)status;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    SCALARS("fmi3SetBoolean");
    if (nValueReferences > 0 && !values)
        return (fmi3Status)front_end_refuse(instance, "fmi3SetBoolean", "values is NULL");
    int *wide = malloc((nValueReferences + 1) * sizeof *wide);
    if (!wide) return fmi3Error;
    for (size_t i = 0; i < nValueReferences; ++i) wide[i] = values[i] ? fmi2True : fmi2False;
    fmi2Status status = fmi2SetBoolean(instance, valueReferences, nValueReferences, wide);
    free(wide);
    return (fmi3Status)status;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, fmi3String values[], size_t nValues) {
    SCALARS("fmi3GetString");
    return (fmi3Status)fmi2GetString(instance, valueReferences, nValueReferences, values);
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const fmi3String values[], size_t nValues) {
    SCALARS("fmi3SetString");
    return (fmi3Status)fmi2SetString(instance, valueReferences, nValueReferences, values);
}

/* The types this FMU has no variable of: nothing to get or set. */
static fmi3Status no_such_type(fmi3Instance instance, const char *call, const char *type,
                               const fmi3ValueReference vr[], size_t nvr) {
    if (!instance) return fmi3Error;
    char why[256];
    if (nvr > 0 && vr)
        snprintf(why, sizeof why, "value reference %u is not a %s variable: this FMU has none",
                 vr[0], type);
    else
        snprintf(why, sizeof why, "this FMU has no %s variable", type);
    return (fmi3Status)front_end_refuse(instance, call, why);
}

#define NO_SUCH_TYPE(Type, CType)                                                              \
    fmi3Status fmi3Get##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, CType values[], size_t nValues) {      \
        (void)values, (void)nValues;                                                          \
        return no_such_type(instance, "fmi3Get" #Type, #Type, valueReferences, nValueReferences); \
    }                                                                                         \
    fmi3Status fmi3Set##Type(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const CType values[], size_t nValues) { \
        (void)values, (void)nValues;                                                          \
        return no_such_type(instance, "fmi3Set" #Type, #Type, valueReferences, nValueReferences); \
    }

NO_SUCH_TYPE(Float32, fmi3Float32)
NO_SUCH_TYPE(Int8, fmi3Int8)
NO_SUCH_TYPE(UInt8, fmi3UInt8)
NO_SUCH_TYPE(Int16, fmi3Int16)
NO_SUCH_TYPE(UInt16, fmi3UInt16)
NO_SUCH_TYPE(UInt32, fmi3UInt32)
NO_SUCH_TYPE(UInt64, fmi3UInt64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(instance, "fmi3GetBinary", "Binary", valueReferences, nValueReferences);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueSizes, (void)values, (void)nValues;
    return no_such_type(instance, "fmi3SetBinary", "Binary", valueReferences, nValueReferences);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, "fmi3GetClock", "Clock", valueReferences, nValueReferences);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)values;
    return no_such_type(instance, "fmi3SetClock", "Clock", valueReferences, nValueReferences);
}

/* --- FMU states: the FMI 2.0 face's, byte for byte ------------------------------------------ */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2GetFMUstate(instance, FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    return (fmi3Status)fmi2SetFMUstate(instance, FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2FreeFMUstate(instance, FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    return (fmi3Status)fmi2SerializedFMUstateSize(instance, FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    return (fmi3Status)fmi2SerializeFMUstate(instance, FMUState, (fmi2Byte *)serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    return (fmi3Status)fmi2DeSerializeFMUstate(instance, (const fmi2Byte *)serializedState, size,
                                               FMUState);
}

/* --- capabilities this FMU does not declare: fmi3Error, with the reason --------------------- */
#define UNSUPPORTED(call, why) return (fmi3Status)front_end_refuse(instance, call, why)
#define NO_EVENT_MODE "this FMU has no event mode (hasEventMode=false)"
#define NO_MODEL_EXCHANGE "this FMU supports co-simulation only (no model exchange)"
#define NO_CLOCKS "this FMU has no clocks"

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterEventMode", NO_EVENT_MODE);
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterStepMode", NO_EVENT_MODE " : it is in Step Mode after initialization");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    UNSUPPORTED("fmi3UpdateDiscreteStates", NO_EVENT_MODE);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    UNSUPPORTED("fmi3EvaluateDiscreteStates", NO_CLOCKS);
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference, (void)nDependencies;
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies",
                "providesPerElementDependencies is false: the dependencies are in <ModelStructure>");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent, (void)elementIndicesOfDependent, (void)independents;
    (void)elementIndicesOfIndependents, (void)dependencyKinds, (void)nDependencies;
    UNSUPPORTED("fmi3GetVariableDependencies",
                "providesPerElementDependencies is false: the dependencies are in <ModelStructure>");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    UNSUPPORTED("fmi3GetDirectionalDerivative", "providesDirectionalDerivatives is false");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed;
    (void)sensitivity, (void)nSensitivity;
    UNSUPPORTED("fmi3GetAdjointDerivative", "providesAdjointDerivatives is false");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    UNSUPPORTED("fmi3GetOutputDerivatives", "maxOutputDerivativeOrder is 0 for this FMU");
}

#define CLOCK_FUNCTION(name, ...)                                                              \
    fmi3Status name(fmi3Instance instance, const fmi3ValueReference valueReferences[],         \
                    size_t nValueReferences, __VA_ARGS__) {                                    \
        (void)valueReferences, (void)nValueReferences;                                         \
        UNSUPPORTED(#name, NO_CLOCKS);                                                         \
    }

CLOCK_FUNCTION(fmi3GetIntervalDecimal, fmi3Float64 intervals[] __attribute__((unused)),
               fmi3IntervalQualifier qualifiers[] __attribute__((unused)))
CLOCK_FUNCTION(fmi3GetIntervalFraction, fmi3UInt64 counters[] __attribute__((unused)),
               fmi3UInt64 resolutions[] __attribute__((unused)),
               fmi3IntervalQualifier qualifiers[] __attribute__((unused)))
CLOCK_FUNCTION(fmi3GetShiftDecimal, fmi3Float64 shifts[] __attribute__((unused)))
CLOCK_FUNCTION(fmi3GetShiftFraction, fmi3UInt64 counters[] __attribute__((unused)),
               fmi3UInt64 resolutions[] __attribute__((unused)))
CLOCK_FUNCTION(fmi3SetIntervalDecimal, const fmi3Float64 intervals[] __attribute__((unused)))
CLOCK_FUNCTION(fmi3SetIntervalFraction, const fmi3UInt64 counters[] __attribute__((unused)),
               const fmi3UInt64 resolutions[] __attribute__((unused)))
CLOCK_FUNCTION(fmi3SetShiftDecimal, const fmi3Float64 shifts[] __attribute__((unused)))
CLOCK_FUNCTION(fmi3SetShiftFraction, const fmi3UInt64 counters[] __attribute__((unused)),
               const fmi3UInt64 resolutions[] __attribute__((unused)))

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition", "this FMU supports co-simulation only (no "
                "scheduled execution)");
}

/* Model exchange. */
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    UNSUPPORTED("fmi3EnterContinuousTimeMode", NO_MODEL_EXCHANGE);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    UNSUPPORTED("fmi3CompletedIntegratorStep", NO_MODEL_EXCHANGE);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    UNSUPPORTED("fmi3SetTime", NO_MODEL_EXCHANGE);
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates, (void)nContinuousStates;
    UNSUPPORTED("fmi3SetContinuousStates", NO_MODEL_EXCHANGE);
}

#define ME_ARRAY_FUNCTION(name, argument)                                                      \
    fmi3Status name(fmi3Instance instance, fmi3Float64 argument[], size_t n) {                 \
        (void)argument, (void)n;                                                               \
        UNSUPPORTED(#name, NO_MODEL_EXCHANGE);                                                 \
    }

ME_ARRAY_FUNCTION(fmi3GetContinuousStateDerivatives, derivatives)
ME_ARRAY_FUNCTION(fmi3GetEventIndicators, eventIndicators)
ME_ARRAY_FUNCTION(fmi3GetContinuousStates, continuousStates)
ME_ARRAY_FUNCTION(fmi3GetNominalsOfContinuousStates, nominals)

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    UNSUPPORTED("fmi3GetNumberOfEventIndicators", NO_MODEL_EXCHANGE);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    UNSUPPORTED("fmi3GetNumberOfContinuousStates", NO_MODEL_EXCHANGE);
}
