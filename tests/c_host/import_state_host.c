/*
 * A C host that shows the import state of the Python its FMUs run in, for the tests (issue 27):
 * the host has no Python of its own; the FMUs' front end starts one in the process (with
 * RTLD_GLOBAL), and the host reads that interpreter's sys.path, sys.modules, sys.meta_path and
 * sys.path_importer_cache through its C API, looked up with dlsym once an FMU has started it.
 *
 * usage: import_state_host CYCLES THREADS INSTANCE...
 *   INSTANCE is NAME,LIBRARY,RESOURCE_URI,GUID (as threaded_host.c takes, without the VRs).
 *   A cycle, for each INSTANCE in turn: THREADS threads instantiate it at the same moment (one
 *   instance each), then THREADS threads set it up, initialize it, take one step, terminate and
 *   free it at the same moment. One cycle runs first (Python starts in it); the state is shown
 *   after it ("BEFORE"), while the instances of the first FMU of the next cycle live ("LIVE"),
 *   and after CYCLES more cycles ("AFTER"), each as one line "LABEL {json}" on stdout.
 * Exit codes: 0 done; 1 usage; 2 a library or the Python API; 3 an FMI call failed.
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MAX_INSTANCES 8
#define MAX_THREADS 8

typedef struct {
    char spec[8192];
    const char *name, *library, *uri, *guid;
    void *lib;
} Fmu;

typedef struct {
    Fmu *fmu;
    fmi2Component c;
    int failed;
} Slot;

static Fmu fmus[MAX_INSTANCES];
static Slot slots[MAX_THREADS];
static int n_fmus, n_threads;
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

#define SYMBOL(type, name) type##TYPE *name = (type##TYPE *)dlsym(s->fmu->lib, #type)

static void *instantiate_one(void *arg) {
    Slot *s = (Slot *)arg;
    SYMBOL(fmi2Instantiate, instantiate);
    pthread_barrier_wait(&barrier);
    char name[256];
    snprintf(name, sizeof name, "%s%d", s->fmu->name, (int)(s - slots));
    s->c = instantiate ? instantiate(name, fmi2CoSimulation, s->fmu->guid, s->fmu->uri,
                                     &callbacks, fmi2False, fmi2False) : NULL;
    s->failed = s->c == NULL;
    return NULL;
}

static void *run_and_free_one(void *arg) {
    Slot *s = (Slot *)arg;
    SYMBOL(fmi2SetupExperiment, setup);
    SYMBOL(fmi2EnterInitializationMode, enter);
    SYMBOL(fmi2ExitInitializationMode, leave);
    SYMBOL(fmi2DoStep, step);
    SYMBOL(fmi2Terminate, terminate);
    SYMBOL(fmi2FreeInstance, free_instance);
    pthread_barrier_wait(&barrier);
    if (!s->c) return NULL;
    if (setup(s->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning || enter(s->c) > fmi2Warning ||
        leave(s->c) > fmi2Warning || step(s->c, 0.0, 1e-3, fmi2True) > fmi2Warning ||
        terminate(s->c) > fmi2Warning)
        s->failed = 1;
    free_instance(s->c);
    s->c = NULL;
    return NULL;
}

static int on_threads(Fmu *fmu, void *(*work)(void *)) {
    pthread_t threads[MAX_THREADS];
    pthread_barrier_init(&barrier, NULL, (unsigned)n_threads);
    for (int i = 0; i < n_threads; ++i) {
        slots[i].fmu = fmu;
        pthread_create(&threads[i], NULL, work, &slots[i]);
    }
    for (int i = 0; i < n_threads; ++i) pthread_join(threads[i], NULL);
    pthread_barrier_destroy(&barrier);
    int failed = 0;
    for (int i = 0; i < n_threads; ++i) failed |= slots[i].failed;
    return failed;
}

/* The interpreter's import state, through the C API of the Python the FMUs started. */
static int show(const char *label) {
    int (*ensure)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    void (*release)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "PyGILState_Release");
    int (*run)(const char *) = (int (*)(const char *))dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
    if (!ensure || !release || !run) {
        fprintf(stderr, "no Python API in the process\n");
        return 2;
    }
    char code[2048];
    snprintf(code, sizeof code,
             "import json as _j, sys as _s\n"
             "print(%s + ' ' + _j.dumps({'path': _s.path, 'modules': sorted(_s.modules), "
             "'meta_path': [repr(f) for f in _s.meta_path], "
             "'cache': sorted(k for k in _s.path_importer_cache if isinstance(k, str))}), "
             "flush=True)\n"
             "del _j, _s\n",
             label);
    fflush(stdout);
    int gil = ensure();
    int failed = run(code);
    release(gil);
    return failed ? 2 : 0;
}

static int cycle(int show_live) {
    for (int i = 0; i < n_fmus; ++i) {
        if (on_threads(&fmus[i], instantiate_one)) return 3;
        if (show_live && i == 0 && show("'LIVE'")) return 2;
        if (on_threads(&fmus[i], run_and_free_one)) return 3;
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc < 4 || argc - 3 > MAX_INSTANCES) {
        fprintf(stderr, "usage: %s CYCLES THREADS INSTANCE...\n", argv[0]);
        return 1;
    }
    int cycles = atoi(argv[1]);
    n_threads = atoi(argv[2]);
    if (n_threads < 1 || n_threads > MAX_THREADS) return 1;
    n_fmus = argc - 3;
    for (int i = 0; i < n_fmus; ++i) {
        Fmu *f = &fmus[i];
        snprintf(f->spec, sizeof f->spec, "%s", argv[3 + i]);
        char *save = NULL;
        f->name = strtok_r(f->spec, ",", &save);
        f->library = strtok_r(NULL, ",", &save);
        f->uri = strtok_r(NULL, ",", &save);
        f->guid = strtok_r(NULL, ",", &save);
        if (!f->guid) return 1;
        if (!(f->lib = dlopen(f->library, RTLD_NOW | RTLD_LOCAL))) {
            fprintf(stderr, "%s\n", dlerror());
            return 2;
        }
    }
    int code = cycle(0);
    if (!code) code = show("'BEFORE'");
    for (int k = 0; !code && k < cycles; ++k) code = cycle(k == 0);
    if (!code) code = show("'AFTER'");
    return code;
}
