/*
 * The FMU state round trip in a C host, for the tests (Linux, and its Windows build under wine).
 *
 * One FMU, three instances in turn:
 *   1. instantiate, set the start values, set up, initialize, N steps of H; fmi2GetFMUstate,
 *      fmi2SerializedFMUstateSize, fmi2SerializeFMUstate; the bytes are written to STATE_FILE;
 *      the state and the instance are freed;
 *   2. a fresh instance (no start values set, not initialized): fmi2DeSerializeFMUstate of the
 *      bytes read back from STATE_FILE (or from the file of a `load:` argument: a state another
 *      build wrote), fmi2SetFMUstate, M steps from t = N H;
 *   3. a fresh instance as in 1, N + M steps uninterrupted.
 * After every step of 2 and 3 the chosen outputs are printed on standard output, as
 *   restored T V1 V2 ...        (M lines)
 *   uninterrupted T V1 V2 ...   (N + M lines)
 * with %.17g, so that the two can be compared bit for bit; and once `state_bytes SIZE`.
 *
 * usage: state_host LIBRARY RESOURCE_URI GUID H N M STATE_FILE ARG...
 *   ARG is r:VR=VALUE, i:VR=VALUE or b:VR=0|1 (a start value of a Real, Integer or Boolean, set
 *   after fmi2Instantiate), o:VR (a Real output to print) or load:FILE.
 *
 * Exit codes: 0 done; 1 usage or a file; 2 the library; 3 an FMI call failed. Every FMI call's
 * status is checked; a failure is named on standard error.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#include "dl_compat.h" /* dlopen: LoadLibraryEx in the Windows build */

#define MAX_ITEMS 256

typedef struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Api;

typedef struct { char kind; fmi2ValueReference vr; double value; } Start;

static Api api;
static const char *library, *uri, *guid;
static Start starts[MAX_ITEMS];
static int n_starts;
static fmi2ValueReference outputs[MAX_ITEMS];
static int n_outputs;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s %s status %d] ", instance ? instance : "?", category ? category : "",
            status);
    va_start(args, message);
    vfprintf(stderr, message, args); /* FMI 2.0: the message is a format string */
    va_end(args);
    fputc('\n', stderr);
}

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

/* An FMI call whose status is worse than fmi2Warning ends the program, naming it. */
static void check(fmi2Status status, const char *instance, const char *what) {
    if (status > fmi2Warning) {
        fprintf(stderr, "%s: %s failed (status %d)\n", instance, what, (int)status);
        exit(3);
    }
}

static void *symbol(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "%s: missing symbol %s\n", library, name);
        exit(2);
    }
    return f;
}

static fmi2Component instantiate(const char *name) {
    fmi2Component c = api.instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False,
                                      fmi2False);
    if (!c) {
        fprintf(stderr, "%s: fmi2Instantiate failed\n", name);
        exit(3);
    }
    return c;
}

/* Instantiated, its start values set, set up and initialized at t = 0. */
static fmi2Component initialized(const char *name) {
    fmi2Component c = instantiate(name);
    for (int i = 0; i < n_starts; ++i) {
        Start *s = &starts[i];
        if (s->kind == 'r') {
            check(api.set_real(c, &s->vr, 1, &s->value), name, "fmi2SetReal");
        } else if (s->kind == 'i') {
            fmi2Integer v = (fmi2Integer)s->value;
            check(api.set_integer(c, &s->vr, 1, &v), name, "fmi2SetInteger");
        } else {
            fmi2Boolean v = s->value != 0.0;
            check(api.set_boolean(c, &s->vr, 1, &v), name, "fmi2SetBoolean");
        }
    }
    check(api.setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), name, "fmi2SetupExperiment");
    check(api.enter_init(c), name, "fmi2EnterInitializationMode");
    check(api.exit_init(c), name, "fmi2ExitInitializationMode");
    return c;
}

/* Steps first .. first + count - 1 of size h; after each, the outputs (when label is not NULL). */
static void steps(fmi2Component c, const char *name, double h, long first, long count,
                  const char *label) {
    for (long k = first; k < first + count; ++k) {
        double t = (double)k * h;
        if (api.do_step(c, t, h, fmi2True) > fmi2Warning) {
            fprintf(stderr, "%s: fmi2DoStep at t = %.17g s failed\n", name, t);
            exit(3);
        }
        if (!label) continue;
        printf("%s %.17g", label, (double)(k + 1) * h);
        for (int j = 0; j < n_outputs; ++j) {
            double v;
            check(api.get_real(c, &outputs[j], 1, &v), name, "fmi2GetReal");
            printf(" %.17g", v);
        }
        printf("\n");
    }
}

static void end(fmi2Component c, const char *name) {
    check(api.terminate(c), name, "fmi2Terminate");
    api.free_instance(c);
}

static char *read_bytes(const char *path, size_t *size) {
    FILE *in = fopen(path, "rb");
    if (!in) {
        perror(path);
        exit(1);
    }
    fseek(in, 0, SEEK_END);
    long length = ftell(in);
    fseek(in, 0, SEEK_SET);
    char *bytes = malloc(length > 0 ? (size_t)length : 1);
    if (length <= 0 || !bytes || fread(bytes, 1, (size_t)length, in) != (size_t)length) {
        fprintf(stderr, "%s: cannot read its %ld bytes\n", path, length);
        exit(1);
    }
    fclose(in);
    *size = (size_t)length;
    return bytes;
}

int main(int argc, char **argv) {
    if (argc < 8) {
        fprintf(stderr, "usage: %s LIBRARY RESOURCE_URI GUID H N M STATE_FILE ARG...\n", argv[0]);
        return 1;
    }
    library = argv[1];
    uri = argv[2];
    guid = argv[3];
    double h = strtod(argv[4], NULL);
    long n = strtol(argv[5], NULL, 10), m = strtol(argv[6], NULL, 10);
    const char *state_file = argv[7], *load = NULL;
    if (!(h > 0.0) || n <= 0 || m <= 0) {
        fprintf(stderr, "H, N and M must be > 0, not %s %s %s\n", argv[4], argv[5], argv[6]);
        return 1;
    }
    for (int i = 8; i < argc; ++i) {
        const char *a = argv[i];
        unsigned long vr;
        double value;
        if (strncmp(a, "load:", 5) == 0) {
            load = a + 5;
        } else if (a[0] == 'o' && sscanf(a, "o:%lu", &vr) == 1 && n_outputs < MAX_ITEMS) {
            outputs[n_outputs++] = (fmi2ValueReference)vr;
        } else if (strchr("rib", a[0]) && a[1] == ':' &&
                   sscanf(a + 2, "%lu=%lf", &vr, &value) == 2 && n_starts < MAX_ITEMS) {
            starts[n_starts++] = (Start){a[0], (fmi2ValueReference)vr, value};
        } else {
            fprintf(stderr, "cannot read argument %s\n", a);
            return 1;
        }
    }
    void *lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s failed: %s\n", library, dlerror());
        return 2;
    }
    api.instantiate = symbol(lib, "fmi2Instantiate");
    api.setup = symbol(lib, "fmi2SetupExperiment");
    api.enter_init = symbol(lib, "fmi2EnterInitializationMode");
    api.exit_init = symbol(lib, "fmi2ExitInitializationMode");
    api.do_step = symbol(lib, "fmi2DoStep");
    api.get_real = symbol(lib, "fmi2GetReal");
    api.set_real = symbol(lib, "fmi2SetReal");
    api.set_integer = symbol(lib, "fmi2SetInteger");
    api.set_boolean = symbol(lib, "fmi2SetBoolean");
    api.get_state = symbol(lib, "fmi2GetFMUstate");
    api.set_state = symbol(lib, "fmi2SetFMUstate");
    api.free_state = symbol(lib, "fmi2FreeFMUstate");
    api.state_size = symbol(lib, "fmi2SerializedFMUstateSize");
    api.serialize = symbol(lib, "fmi2SerializeFMUstate");
    api.deserialize = symbol(lib, "fmi2DeSerializeFMUstate");
    api.terminate = symbol(lib, "fmi2Terminate");
    api.free_instance = symbol(lib, "fmi2FreeInstance");

    /* 1. N steps, the state saved to STATE_FILE, the instance freed. */
    fmi2Component first = initialized("saved");
    steps(first, "saved", h, 0, n, NULL);
    fmi2FMUstate state = NULL;
    check(api.get_state(first, &state), "saved", "fmi2GetFMUstate");
    size_t size = 0;
    check(api.state_size(first, state, &size), "saved", "fmi2SerializedFMUstateSize");
    char *bytes = malloc(size ? size : 1);
    if (!bytes) return 1;
    check(api.serialize(first, state, (fmi2Byte *)bytes, size), "saved", "fmi2SerializeFMUstate");
    check(api.free_state(first, &state), "saved", "fmi2FreeFMUstate");
    end(first, "saved");
    FILE *out = fopen(state_file, "wb");
    if (!out || fwrite(bytes, 1, size, out) != size || fclose(out) != 0) {
        fprintf(stderr, "%s: cannot write the %lu bytes of the state\n", state_file,
                (unsigned long)size);
        return 1;
    }
    free(bytes);
    printf("state_bytes %lu\n", (unsigned long)size);

    /* 2. A fresh instance from the bytes on file, M steps. */
    bytes = read_bytes(load ? load : state_file, &size);
    fmi2Component second = instantiate("restored");
    state = NULL;
    check(api.deserialize(second, (const fmi2Byte *)bytes, size, &state), "restored",
          "fmi2DeSerializeFMUstate");
    free(bytes);
    check(api.set_state(second, state), "restored", "fmi2SetFMUstate");
    check(api.free_state(second, &state), "restored", "fmi2FreeFMUstate");
    steps(second, "restored", h, n, m, "restored");
    end(second, "restored");

    /* 3. N + M steps uninterrupted. */
    fmi2Component third = initialized("uninterrupted");
    steps(third, "uninterrupted", h, 0, n + m, "uninterrupted");
    end(third, "uninterrupted");
    return 0;
}
