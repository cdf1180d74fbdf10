/*
 * A minimal non-Python FMI 2.0 co-simulation host, for the tests.
 *
 * It dlopens an FMU's binary, instantiates it, initializes it, holds the winch torques at
 * r * tension (so that the plant stays at rest), and does 10 steps of 1 ms, printing the EE
 * height after each. A pythonfmu binary is not linked to libpython, so dlopen fails here
 * unless libpython is preloaded (LD_PRELOAD).
 *
 * usage: host LIBRARY RESOURCE_URI GUID VR_ZETA1 VR_TAU1 VR_X1
 *   (the three values of zeta, tau and x have consecutive value references)
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status;
typedef int fmi2Boolean;

typedef struct {
    void (*logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

static void logger(void *env, const char *instance, fmi2Status status, const char *category,
                   const char *message, ...) {
    va_list args;
    (void)env;
    (void)category;
    fprintf(stderr, "[%s status %d] ", instance, status);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

#define LOAD(type, name)                                                   \
    type name = (type)dlsym(lib, #name);                                   \
    if (!name) {                                                           \
        fprintf(stderr, "missing symbol %s\n", #name);                     \
        return 3;                                                          \
    }

typedef fmi2Component (*Instantiate)(const char *, int, const char *, const char *,
                                     const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef fmi2Status (*Setup)(fmi2Component, fmi2Boolean, double, double, fmi2Boolean, double);
typedef fmi2Status (*Simple)(fmi2Component);
typedef fmi2Status (*Step)(fmi2Component, double, double, fmi2Boolean);
typedef fmi2Status (*Reals)(fmi2Component, const fmi2ValueReference *, size_t, double *);
typedef fmi2Status (*SetReals)(fmi2Component, const fmi2ValueReference *, size_t, const double *);
typedef void (*Free)(fmi2Component);

int main(int argc, char **argv) {
    if (argc != 7) {
        fprintf(stderr, "usage: %s LIBRARY RESOURCE_URI GUID VR_ZETA1 VR_TAU1 VR_X1\n", argv[0]);
        return 1;
    }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen failed: %s\n", dlerror());
        return 2;
    }
    LOAD(Instantiate, fmi2Instantiate)
    LOAD(Setup, fmi2SetupExperiment)
    LOAD(Simple, fmi2EnterInitializationMode)
    LOAD(Simple, fmi2ExitInitializationMode)
    LOAD(Simple, fmi2Terminate)
    LOAD(Step, fmi2DoStep)
    LOAD(Reals, fmi2GetReal)
    LOAD(SetReals, fmi2SetReal)
    LOAD(Free, fmi2FreeInstance)

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("plant", 1 /* fmi2CoSimulation */, argv[3], argv[2],
                                      &callbacks, 0, 1);
    if (!c) {
        fprintf(stderr, "fmi2Instantiate failed\n");
        return 4;
    }
    fmi2ValueReference zeta[3], tau[3], x[3];
    for (int i = 0; i < 3; ++i) {
        zeta[i] = (fmi2ValueReference)atoi(argv[4]) + i;
        tau[i] = (fmi2ValueReference)atoi(argv[5]) + i;
        x[i] = (fmi2ValueReference)atoi(argv[6]) + i;
    }
    if (fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) || fmi2EnterInitializationMode(c) ||
        fmi2ExitInitializationMode(c)) {
        fprintf(stderr, "initialization failed\n");
        return 5;
    }
    double t[3], torque[3], pos[3];
    fmi2GetReal(c, tau, 3, t);
    for (int i = 0; i < 3; ++i) torque[i] = 0.05 * t[i]; /* default drum radius r = 0.05 m/rad */
    fmi2SetReal(c, zeta, 3, torque);
    for (int k = 0; k < 10; ++k) {
        if (fmi2DoStep(c, k * 1e-3, 1e-3, 1)) {
            fprintf(stderr, "fmi2DoStep failed at step %d\n", k);
            return 6;
        }
        fmi2GetReal(c, x, 3, pos);
        printf("step %d t %.3f x %.9f %.9f %.9f\n", k + 1, (k + 1) * 1e-3, pos[0], pos[1], pos[2]);
    }
    fmi2Terminate(c);
    fmi2FreeInstance(c);
    return 0;
}
