/*
 * A multi-threaded FMI 2.0 co-simulation host in C, for the tests: every FMU instance on a
 * thread of its own, all instantiated at the same moment (behind a barrier), then initialized,
 * stepped and freed concurrently, as multi-threaded masters do. No Python in the host.
 *
 * usage: threaded_host threads|sequential STEPS H INSTANCE...
 *   INSTANCE is NAME,LIBRARY,RESOURCE_URI,GUID,VR[:VR...]: the Real variables printed after
 *   the last step. "sequential" runs the same instances one after the other on the main thread
 *   (the reference for the threaded run's values).
 *
 * Prints one line per instance, "NAME v1 v2 ..." (%.17g), in the order given, and to stderr
 * "instantiated NAME SECONDS", the wall time of its fmi2Instantiate call.
 * Exit codes: 0 done; 1 usage; 2 a library; 3 an FMI call failed.
 */
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "fmi2Functions.h"
#include "dl_compat.h" /* dlopen: LoadLibraryEx in the Windows build */

#define MAX_INSTANCES 16
#define MAX_VRS 64

typedef struct {
    char spec[8192];
    const char *name, *library, *uri, *guid;
    fmi2ValueReference vrs[MAX_VRS];
    size_t n_vrs;
    double values[MAX_VRS];
    double instantiate_seconds;
    int failed; /* 0, or the exit code */
    char why[512];
} Instance;

static Instance instances[MAX_INSTANCES];
static int n_instances, steps;
static double h;
static pthread_barrier_t barrier;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    if (status < fmi2Error) return;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %s status %d] ", instance ? instance : "?", category ? category : "",
            (int)status);
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static int fail(Instance *in, int code, const char *what) {
    snprintf(in->why, sizeof in->why, "%s failed", what ? what : "?");
    in->failed = code;
    return code;
}

#define SYMBOL(type, name)                                                                    \
    type##TYPE *name = (type##TYPE *)dlsym(lib, #type);                                      \
    if (!name) return fail(in, 2, "dlsym " #type)
#define CALL(expr, what)                                                                      \
    if ((expr) > fmi2Warning) return fail(in, 3, what)

static int run(Instance *in, int wait) {
    void *lib = dlopen(in->library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) return fail(in, 2, dlerror());
    SYMBOL(fmi2Instantiate, instantiate);
    SYMBOL(fmi2SetupExperiment, setup);
    SYMBOL(fmi2EnterInitializationMode, enter);
    SYMBOL(fmi2ExitInitializationMode, leave);
    SYMBOL(fmi2DoStep, step);
    SYMBOL(fmi2GetReal, get_real);
    SYMBOL(fmi2Terminate, terminate);
    SYMBOL(fmi2FreeInstance, free_instance);
    if (wait) pthread_barrier_wait(&barrier); /* every thread instantiates at once */
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    fmi2Component c = instantiate(in->name, fmi2CoSimulation, in->guid, in->uri, &callbacks,
                                  fmi2False, fmi2False);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    in->instantiate_seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    if (!c) return fail(in, 3, "fmi2Instantiate");
    CALL(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    CALL(enter(c), "fmi2EnterInitializationMode");
    CALL(leave(c), "fmi2ExitInitializationMode");
    for (int k = 0; k < steps; ++k) CALL(step(c, k * h, h, fmi2True), "fmi2DoStep");
    CALL(get_real(c, in->vrs, in->n_vrs, in->values), "fmi2GetReal");
    CALL(terminate(c), "fmi2Terminate");
    free_instance(c);
    return 0;
}

static void *thread_main(void *arg) {
    run((Instance *)arg, 1);
    return NULL;
}

static int parse(Instance *in, const char *spec) {
    snprintf(in->spec, sizeof in->spec, "%s", spec);
    char *save = NULL;
    in->name = strtok_r(in->spec, ",", &save);
    in->library = strtok_r(NULL, ",", &save);
    in->uri = strtok_r(NULL, ",", &save);
    in->guid = strtok_r(NULL, ",", &save);
    char *vrs = strtok_r(NULL, ",", &save);
    if (!in->name || !in->library || !in->uri || !in->guid || !vrs) return 0;
    for (char *v = strtok_r(vrs, ":", &save); v && in->n_vrs < MAX_VRS; v = strtok_r(NULL, ":", &save))
        in->vrs[in->n_vrs++] = (fmi2ValueReference)strtoul(v, NULL, 10);
    return in->n_vrs > 0;
}

int main(int argc, char **argv) {
    if (argc < 5 || argc - 4 > MAX_INSTANCES) {
        fprintf(stderr, "usage: %s threads|sequential STEPS H INSTANCE...\n", argv[0]);
        return 1;
    }
    int threaded = strcmp(argv[1], "threads") == 0;
    steps = atoi(argv[2]);
    h = atof(argv[3]);
    n_instances = argc - 4;
    for (int i = 0; i < n_instances; ++i)
        if (!parse(&instances[i], argv[4 + i])) {
            fprintf(stderr, "bad instance: %s\n", argv[4 + i]);
            return 1;
        }
    if (threaded) {
        pthread_t threads[MAX_INSTANCES];
        pthread_barrier_init(&barrier, NULL, (unsigned)n_instances);
        for (int i = 0; i < n_instances; ++i) pthread_create(&threads[i], NULL, thread_main, &instances[i]);
        for (int i = 0; i < n_instances; ++i) pthread_join(threads[i], NULL);
    } else {
        for (int i = 0; i < n_instances; ++i) run(&instances[i], 0);
    }
    int code = 0;
    for (int i = 0; i < n_instances; ++i) {
        Instance *in = &instances[i];
        if (in->failed) {
            fprintf(stderr, "%s: %s\n", in->name, in->why);
            if (!code) code = in->failed;
            continue;
        }
        fprintf(stderr, "instantiated %s %.6f\n", in->name, in->instantiate_seconds);
        printf("%s", in->name);
        for (size_t k = 0; k < in->n_vrs; ++k) printf(" %.17g", in->values[k]);
        printf("\n");
    }
    return code;
}
