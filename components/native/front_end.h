/*
 * What the FMI 3.0 face (fmi3_api.c) uses of the front end that fmi2_api.c implements: the one
 * state table, the value checks, the FMU states and the life cycle are fmi2_api.c's, and the FMI
 * 3.0 face calls the same functions. A face names the calls of the state table (Call) as its
 * standard names them, so that every message names the function the host called.
 */
#ifndef PYFMU_FRONT_END_H
#define PYFMU_FRONT_END_H

#include "model_table.h"

/* The calls of the state table (fmi2_api.c's CALLS). */
typedef enum {
    SET_DEBUG_LOGGING, SETUP_EXPERIMENT, ENTER_INITIALIZATION, EXIT_INITIALIZATION, TERMINATE,
    RESET, CANCEL_STEP, GET_REAL, GET_INTEGER, GET_BOOLEAN, GET_STRING, SET_REAL, SET_INTEGER,
    SET_BOOLEAN, SET_STRING, GET_STATE, SET_STATE, FREE_STATE, SERIALIZED_SIZE, SERIALIZE,
    DESERIALIZE, DO_STEP, DIRECTIONAL_DERIVATIVE, SET_INPUT_DERIVATIVES, GET_OUTPUT_DERIVATIVES,
    GET_STATUS, GET_REAL_STATUS, GET_INTEGER_STATUS, GET_BOOLEAN_STATUS, GET_STRING_STATUS, N_CALLS
} Call;

/* How a face names the calls, the instance's states and the state machine's rule. */
typedef struct {
    const char *calls[N_CALLS];
    const char *phases[7]; /* instantiated, initialization, step complete, step failed,
                              terminated, error, fatal */
    const char *state_machine; /* cited when a call is not allowed, e.g. "FMI 2.0 section 4.2.4" */
} Face;

/* Name the instance's calls and states as ``face`` does (which must outlive the instance). */
void front_end_set_face(void *instance, const Face *face);
/* Refuse the call named ``call`` with the reason (logged as fmi2Error; the instance goes to the
 * error state, as for any refusal): returns fmi2Error. */
int front_end_refuse(void *instance, const char *call, const char *why);
/* The end of the last step taken (or the start time). */
double front_end_last_successful_time(const void *instance);
/* The host's componentEnvironment given at instantiation. */
void *front_end_environment(const void *instance);
/* The variable of this type and value reference, or NULL. */
const Variable *front_end_variable(const void *instance, int type, unsigned vr);
/* The model's table (its independent variable, if it declares one). */
const Model *front_end_model(const void *instance);

#endif
