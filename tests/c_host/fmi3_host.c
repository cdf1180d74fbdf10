/*
 * An FMI 3.0 co-simulation host in C, for the tests: a host with no Python in it, the FMI 3.0
 * counterpart of master.c, threaded_host.c and state_host.c in one program (its Windows build,
 * by mingw-w64, runs under wine). Each mode takes the arguments of its FMI 2.0 counterpart and
 * prints what it prints (%.17g, which gives a double back exactly), so that the two hosts'
 * outputs can be compared as text, bit for bit; where FMI 2.0 has a GUID and a resource URI,
 * FMI 3.0 has an instantiation token and a resource path.
 *
 * usage:
 *   fmi3_host master SYSTEM_FILE OUTPUT_CSV
 *     Jacobi steps as master.c does; SYSTEM_FILE as master.c's, its fmu lines
 *       fmu NAME LIBRARY RESOURCE_PATH TOKEN
 *     and start values `real` (fmi3SetFloat64), `integer` (fmi3SetInt32), `enumeration`
 *     (fmi3SetInt64: an Enumeration is an Int64 in FMI 3.0), `boolean` (fmi3SetBoolean).
 *   fmi3_host threads|sequential STEPS H INSTANCE...
 *     as threaded_host.c: INSTANCE is NAME,LIBRARY,RESOURCE_PATH,TOKEN,VR[:VR...]; every
 *     instance on a thread of its own, instantiated behind a barrier ("threads"), or one after
 *     the other on the main thread ("sequential").
 *   fmi3_host state LIBRARY RESOURCE_PATH TOKEN H N M STATE_FILE ARG...
 *     as state_host.c: N steps, fmi3GetFMUState, fmi3SerializeFMUState to STATE_FILE, the
 *     instance freed; a fresh instance (nothing set) fmi3DeserializeFMUState, fmi3SetFMUState,
 *     M steps ("restored" lines); a third instance N + M steps ("uninterrupted" lines). ARG is
 *     r:VR=VALUE, i:VR=VALUE (Int32), e:VR=VALUE (Enumeration, Int64), b:VR=0|1, o:VR (a
 *     Float64 output printed) or load:FILE.
 *
 * Every fmi3DoStep is checked to have ended where it was asked to (terminateSimulation and
 * earlyReturn false, lastSuccessfulTime = t + h, no event handling needed): else it failed.
 * Exit codes: 0 done; 1 usage or a file; 2 a library; 3 an FMI call failed.
 */
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#include "dl_compat.h" /* dlopen: LoadLibraryEx in the Windows build */

#define MAX_FMUS 16
#define MAX_ITEMS 4096
#define MAX_VRS 64

/* --- the functions of one library ------------------------------------------------------------ */
typedef struct {
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3DoStepTYPE *do_step;
    fmi3GetFloat64TYPE *get_float64;
    fmi3SetFloat64TYPE *set_float64;
    fmi3SetInt32TYPE *set_int32;
    fmi3SetInt64TYPE *set_int64;
    fmi3SetBooleanTYPE *set_boolean;
    fmi3GetFMUStateTYPE *get_state;
    fmi3SetFMUStateTYPE *set_state;
    fmi3FreeFMUStateTYPE *free_state;
    fmi3SerializedFMUStateSizeTYPE *state_size;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
    fmi3TerminateTYPE *terminate;
    fmi3FreeInstanceTYPE *free_instance;
} Api;

/* The library's functions into *api; NULL, or the first symbol missing. */
static const char *load_api(void *lib, Api *api) {
#define SYMBOL(field, name)                                                                   \
    if (!(api->field = (void *)dlsym(lib, name))) return name;
    SYMBOL(instantiate, "fmi3InstantiateCoSimulation")
    SYMBOL(enter_init, "fmi3EnterInitializationMode")
    SYMBOL(exit_init, "fmi3ExitInitializationMode")
    SYMBOL(do_step, "fmi3DoStep")
    SYMBOL(get_float64, "fmi3GetFloat64")
    SYMBOL(set_float64, "fmi3SetFloat64")
    SYMBOL(set_int32, "fmi3SetInt32")
    SYMBOL(set_int64, "fmi3SetInt64")
    SYMBOL(set_boolean, "fmi3SetBoolean")
    SYMBOL(get_state, "fmi3GetFMUState")
    SYMBOL(set_state, "fmi3SetFMUState")
    SYMBOL(free_state, "fmi3FreeFMUState")
    SYMBOL(state_size, "fmi3SerializedFMUStateSize")
    SYMBOL(serialize, "fmi3SerializeFMUState")
    SYMBOL(deserialize, "fmi3DeserializeFMUState")
    SYMBOL(terminate, "fmi3Terminate")
    SYMBOL(free_instance, "fmi3FreeInstance")
#undef SYMBOL
    return NULL;
}

/* The instance environment is the instance's name; errors_only: a threaded run's quiet logger. */
static int errors_only;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message) {
    if (errors_only && status < fmi3Error) return;
    /* FMI 3.0: the message is text, not a format string */
    fprintf(stderr, "[%s %s status %d] %s\n", env ? (const char *)env : "?",
            category ? category : "", (int)status, message ? message : "");
}

static fmi3Instance instantiate(const Api *api, const char *name, const char *token,
                                const char *resources, fmi3Boolean logging) {
    return api->instantiate(name, token, resources, fmi3False, logging, fmi3False, fmi3False,
                            NULL, 0, (fmi3InstanceEnvironment)name, logger, NULL);
}

/* fmi3DoStep from t by h: fmi3OK or fmi3Warning, and the step ended at t + h as asked. */
static int stepped(const Api *api, fmi3Instance c, double t, double h) {
    fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
    fmi3Float64 last = -1.0;
    fmi3Status status = api->do_step(c, t, h, fmi3True, &event, &terminate, &early, &last);
    return status <= fmi3Warning && !event && !terminate && !early && last == t + h;
}

/* A start value: kind r (Float64), i (Int32), e (Enumeration: Int64) or b (Boolean). */
static fmi3Status set_start(const Api *api, fmi3Instance c, char kind, fmi3ValueReference vr,
                            double value) {
    if (kind == 'r') return api->set_float64(c, &vr, 1, &value, 1);
    if (kind == 'i') {
        fmi3Int32 v = (fmi3Int32)value;
        return api->set_int32(c, &vr, 1, &v, 1);
    }
    if (kind == 'e') {
        fmi3Int64 v = (fmi3Int64)value;
        return api->set_int64(c, &vr, 1, &v, 1);
    }
    fmi3Boolean v = value != 0.0;
    return api->set_boolean(c, &vr, 1, &v, 1);
}

static const char *set_call(char kind) {
    return kind == 'r' ? "fmi3SetFloat64" : kind == 'i' ? "fmi3SetInt32"
         : kind == 'e' ? "fmi3SetInt64" : "fmi3SetBoolean";
}

/* --- master: Jacobi steps, as master.c --------------------------------------------------------- */
typedef struct {
    char name[128];
    Api api;
    fmi3Instance c;
} Fmu;

typedef struct { int fmu; fmi3ValueReference vr; char kind; double value; } Start;
typedef struct { int src; fmi3ValueReference src_vr; int dst; fmi3ValueReference dst_vr; double value; } Link;
typedef struct { int fmu; fmi3ValueReference vr; char label[128]; } Column;

static Fmu fmus[MAX_FMUS];
static int n_fmus;
static Start starts[MAX_ITEMS];
static int n_starts;
static Link links[MAX_ITEMS];
static int n_links;
static Column columns[MAX_ITEMS];
static int n_columns;
static fmi3Boolean logging_on = fmi3False;

#define CALL(f, expr, what)                                                                  \
    if ((expr) > fmi3Warning) {                                                              \
        fprintf(stderr, "%s: %s failed\n", (f)->name, what);                                 \
        return 3;                                                                            \
    }

static int find(const char *name) {
    for (int i = 0; i < n_fmus; ++i)
        if (strcmp(fmus[i].name, name) == 0) return i;
    fprintf(stderr, "unknown FMU instance %s\n", name);
    exit(1);
}

static void add_fmu(const char *name, const char *library, const char *resources,
                    const char *token) {
    if (n_fmus == MAX_FMUS) {
        fprintf(stderr, "more than %d FMUs\n", MAX_FMUS);
        exit(1);
    }
    Fmu *f = &fmus[n_fmus++];
    snprintf(f->name, sizeof f->name, "%s", name);
    void *lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen %s failed: %s\n", library, dlerror());
        exit(2);
    }
    const char *missing = load_api(lib, &f->api);
    if (missing) {
        fprintf(stderr, "%s: missing symbol %s\n", name, missing);
        exit(2);
    }
    f->c = instantiate(&f->api, f->name, token, resources, logging_on);
    if (!f->c) {
        fprintf(stderr, "%s: fmi3InstantiateCoSimulation failed\n", name);
        exit(3);
    }
}

static int read_outputs(int only) {
    for (int i = 0; i < n_links; ++i) {
        Link *l = &links[i];
        Fmu *f = &fmus[l->src];
        if (only >= 0 && l->src != only) continue;
        CALL(f, f->api.get_float64(f->c, &l->src_vr, 1, &l->value, 1), "fmi3GetFloat64")
    }
    return 0;
}

static int write_inputs(int fmu) {
    Fmu *f = &fmus[fmu];
    for (int i = 0; i < n_links; ++i) {
        Link *l = &links[i];
        if (l->dst != fmu) continue;
        CALL(f, f->api.set_float64(f->c, &l->dst_vr, 1, &l->value, 1), "fmi3SetFloat64")
    }
    return 0;
}

static int master(const char *system, const char *csv) {
    FILE *in = fopen(system, "r");
    if (!in) {
        perror(system);
        return 1;
    }
    double t0 = 0.0, h = 0.0;
    long n = 0;
    char line[8192], a[1024], b[1024], c[4096], d[1024], e[1024];
    while (fgets(line, sizeof line, in)) {
        char kind[32];
        if (sscanf(line, "%31s", kind) != 1 || kind[0] == '#') continue;
        if (strcmp(kind, "fmu") == 0 && sscanf(line, "%*s %1023s %1023s %4095s %1023s", a, b, c, d) == 4) {
            add_fmu(a, b, c, d);
        } else if ((strcmp(kind, "real") == 0 || strcmp(kind, "integer") == 0 ||
                    strcmp(kind, "enumeration") == 0 || strcmp(kind, "boolean") == 0) &&
                   sscanf(line, "%*s %1023s %1023s %1023s", a, b, e) == 3 && n_starts < MAX_ITEMS) {
            Start *s = &starts[n_starts++];
            s->fmu = find(a);
            s->vr = (fmi3ValueReference)strtoul(b, NULL, 10);
            s->kind = kind[0] == 'r' ? 'r' : kind[0] == 'i' ? 'i' : kind[0] == 'e' ? 'e' : 'b';
            s->value = strtod(e, NULL);
        } else if (strcmp(kind, "connect") == 0 && n_links < MAX_ITEMS &&
                   sscanf(line, "%*s %1023s %1023s %1023s %1023s", a, b, d, e) == 4) {
            Link *l = &links[n_links++];
            l->src = find(a);
            l->src_vr = (fmi3ValueReference)strtoul(b, NULL, 10);
            l->dst = find(d);
            l->dst_vr = (fmi3ValueReference)strtoul(e, NULL, 10);
        } else if (strcmp(kind, "record") == 0 && n_columns < MAX_ITEMS &&
                   sscanf(line, "%*s %1023s %1023s %127s", a, b, d) == 3) {
            Column *col = &columns[n_columns++];
            col->fmu = find(a);
            col->vr = (fmi3ValueReference)strtoul(b, NULL, 10);
            snprintf(col->label, sizeof col->label, "%s", d);
        } else if (strcmp(kind, "logging") == 0) {
            logging_on = fmi3True;
        } else if (strcmp(kind, "run") == 0 && sscanf(line, "%*s %lf %lf %ld", &t0, &h, &n) == 3) {
        } else {
            fprintf(stderr, "%s: cannot read line: %s", system, line);
            return 1;
        }
    }
    fclose(in);
    if (n_fmus == 0 || n <= 0 || h <= 0.0) {
        fprintf(stderr, "%s: needs at least one fmu line and a run line with N > 0, H > 0\n", system);
        return 1;
    }
    for (int i = 0; i < n_starts; ++i) {
        Start *s = &starts[i];
        Fmu *f = &fmus[s->fmu];
        CALL(f, set_start(&f->api, f->c, s->kind, s->vr, s->value), set_call(s->kind))
    }
    for (int i = 0; i < n_fmus; ++i) {
        Fmu *f = &fmus[i];
        CALL(f, f->api.enter_init(f->c, fmi3False, 0.0, t0, fmi3False, 0.0),
             "fmi3EnterInitializationMode")
        CALL(f, f->api.exit_init(f->c), "fmi3ExitInitializationMode")
    }
    if (read_outputs(-1)) return 3;
    for (int i = 0; i < n_fmus; ++i) /* propagate once, in order: consistent values at t0 */
        if (write_inputs(i) || read_outputs(i)) return 3;

    FILE *out = fopen(csv, "w");
    if (!out) {
        perror(csv);
        return 1;
    }
    fprintf(out, "time");
    for (int j = 0; j < n_columns; ++j) fprintf(out, ",%s", columns[j].label);
    fprintf(out, "\n");
    for (long k = 0; k < n; ++k) {
        double t = t0 + (double)k * h;
        for (int i = 0; i < n_fmus; ++i)
            if (write_inputs(i)) return 3;
        for (int i = 0; i < n_fmus; ++i) {
            if (!stepped(&fmus[i].api, fmus[i].c, t, h)) {
                fprintf(stderr, "%s: fmi3DoStep at t = %.17g s failed\n", fmus[i].name, t);
                fclose(out);
                return 3;
            }
        }
        if (read_outputs(-1)) return 3;
        fprintf(out, "%.17g", t0 + (double)(k + 1) * h);
        for (int j = 0; j < n_columns; ++j) {
            Fmu *f = &fmus[columns[j].fmu];
            double v;
            CALL(f, f->api.get_float64(f->c, &columns[j].vr, 1, &v, 1), "fmi3GetFloat64")
            fprintf(out, ",%.17g", v);
        }
        fprintf(out, "\n");
    }
    fclose(out);
    for (int i = 0; i < n_fmus; ++i) {
        CALL(&fmus[i], fmus[i].api.terminate(fmus[i].c), "fmi3Terminate")
        fmus[i].api.free_instance(fmus[i].c);
    }
    return 0;
}

/* --- threads|sequential: one instance per thread, as threaded_host.c ---------------------------- */
typedef struct {
    char spec[8192];
    const char *name, *library, *resources, *token;
    fmi3ValueReference vrs[MAX_VRS];
    size_t n_vrs;
    double values[MAX_VRS];
    int failed; /* 0, or the exit code */
    char why[512];
} Instance;

static Instance instances[MAX_FMUS];
static int n_instances, n_steps;
static double step_size;
static pthread_barrier_t barrier;

static int fail(Instance *in, int code, const char *what) {
    snprintf(in->why, sizeof in->why, "%s failed", what ? what : "?");
    in->failed = code;
    return code;
}

#define INSTANCE_CALL(expr, what)                                                            \
    if ((expr) > fmi3Warning) return fail(in, 3, what)

static int run_instance(Instance *in, int wait) {
    void *lib = dlopen(in->library, RTLD_NOW | RTLD_LOCAL);
    if (!lib) return fail(in, 2, dlerror());
    Api api;
    const char *missing = load_api(lib, &api);
    if (missing) return fail(in, 2, missing);
    if (wait) pthread_barrier_wait(&barrier); /* every thread instantiates at once */
    fmi3Instance c = instantiate(&api, in->name, in->token, in->resources, fmi3False);
    if (!c) return fail(in, 3, "fmi3InstantiateCoSimulation");
    INSTANCE_CALL(api.enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode");
    INSTANCE_CALL(api.exit_init(c), "fmi3ExitInitializationMode");
    for (int k = 0; k < n_steps; ++k)
        if (!stepped(&api, c, k * step_size, step_size)) return fail(in, 3, "fmi3DoStep");
    INSTANCE_CALL(api.get_float64(c, in->vrs, in->n_vrs, in->values, in->n_vrs), "fmi3GetFloat64");
    INSTANCE_CALL(api.terminate(c), "fmi3Terminate");
    api.free_instance(c);
    return 0;
}

static void *thread_main(void *arg) {
    run_instance((Instance *)arg, 1);
    return NULL;
}

static int parse_instance(Instance *in, const char *spec) {
    snprintf(in->spec, sizeof in->spec, "%s", spec);
    char *save = NULL;
    in->name = strtok_r(in->spec, ",", &save);
    in->library = strtok_r(NULL, ",", &save);
    in->resources = strtok_r(NULL, ",", &save);
    in->token = strtok_r(NULL, ",", &save);
    char *vrs = strtok_r(NULL, ",", &save);
    if (!in->name || !in->library || !in->resources || !in->token || !vrs) return 0;
    for (char *v = strtok_r(vrs, ":", &save); v && in->n_vrs < MAX_VRS; v = strtok_r(NULL, ":", &save))
        in->vrs[in->n_vrs++] = (fmi3ValueReference)strtoul(v, NULL, 10);
    return in->n_vrs > 0;
}

static int threaded(int threads, int argc, char **argv) {
    if (argc < 4 || argc - 3 > MAX_FMUS) {
        fprintf(stderr, "usage: fmi3_host threads|sequential STEPS H INSTANCE...\n");
        return 1;
    }
    errors_only = 1;
    n_steps = atoi(argv[1]);
    step_size = atof(argv[2]);
    n_instances = argc - 3;
    for (int i = 0; i < n_instances; ++i)
        if (!parse_instance(&instances[i], argv[3 + i])) {
            fprintf(stderr, "bad instance: %s\n", argv[3 + i]);
            return 1;
        }
    if (threads) {
        pthread_t ids[MAX_FMUS];
        pthread_barrier_init(&barrier, NULL, (unsigned)n_instances);
        for (int i = 0; i < n_instances; ++i) pthread_create(&ids[i], NULL, thread_main, &instances[i]);
        for (int i = 0; i < n_instances; ++i) pthread_join(ids[i], NULL);
    } else {
        for (int i = 0; i < n_instances; ++i) run_instance(&instances[i], 0);
    }
    int code = 0;
    for (int i = 0; i < n_instances; ++i) {
        Instance *in = &instances[i];
        if (in->failed) {
            fprintf(stderr, "%s: %s\n", in->name, in->why);
            if (!code) code = in->failed;
            continue;
        }
        printf("%s", in->name);
        for (size_t k = 0; k < in->n_vrs; ++k) printf(" %.17g", in->values[k]);
        printf("\n");
    }
    return code;
}

/* --- state: the FMU state round trip, as state_host.c ------------------------------------------ */
static Api state_api;
static const char *state_resources, *state_token;
static fmi3ValueReference outputs[MAX_ITEMS];
static int n_outputs;

/* An FMI call whose status is worse than fmi3Warning ends the program, naming it. */
static void check(fmi3Status status, const char *instance, const char *what) {
    if (status > fmi3Warning) {
        fprintf(stderr, "%s: %s failed (status %d)\n", instance, what, (int)status);
        exit(3);
    }
}

static fmi3Instance fresh(const char *name) {
    fmi3Instance c = instantiate(&state_api, name, state_token, state_resources, fmi3False);
    if (!c) {
        fprintf(stderr, "%s: fmi3InstantiateCoSimulation failed\n", name);
        exit(3);
    }
    return c;
}

/* Instantiated, its start values set, initialized at t = 0. */
static fmi3Instance initialized(const char *name) {
    fmi3Instance c = fresh(name);
    for (int i = 0; i < n_starts; ++i)
        check(set_start(&state_api, c, starts[i].kind, starts[i].vr, starts[i].value), name,
              set_call(starts[i].kind));
    check(state_api.enter_init(c, fmi3False, 0.0, 0.0, fmi3False, 0.0), name,
          "fmi3EnterInitializationMode");
    check(state_api.exit_init(c), name, "fmi3ExitInitializationMode");
    return c;
}

/* Steps first .. first + count - 1 of size h; after each, the outputs (when label is not NULL). */
static void steps(fmi3Instance c, const char *name, double h, long first, long count,
                  const char *label) {
    for (long k = first; k < first + count; ++k) {
        double t = (double)k * h;
        if (!stepped(&state_api, c, t, h)) {
            fprintf(stderr, "%s: fmi3DoStep at t = %.17g s failed\n", name, t);
            exit(3);
        }
        if (!label) continue;
        printf("%s %.17g", label, (double)(k + 1) * h);
        for (int j = 0; j < n_outputs; ++j) {
            double v;
            check(state_api.get_float64(c, &outputs[j], 1, &v, 1), name, "fmi3GetFloat64");
            printf(" %.17g", v);
        }
        printf("\n");
    }
}

static void end(fmi3Instance c, const char *name) {
    check(state_api.terminate(c), name, "fmi3Terminate");
    state_api.free_instance(c);
}

static unsigned char *read_bytes(const char *path, size_t *size) {
    FILE *in = fopen(path, "rb");
    if (!in) {
        perror(path);
        exit(1);
    }
    fseek(in, 0, SEEK_END);
    long length = ftell(in);
    fseek(in, 0, SEEK_SET);
    unsigned char *bytes = malloc(length > 0 ? (size_t)length : 1);
    if (length <= 0 || !bytes || fread(bytes, 1, (size_t)length, in) != (size_t)length) {
        fprintf(stderr, "%s: cannot read its %ld bytes\n", path, length);
        exit(1);
    }
    fclose(in);
    *size = (size_t)length;
    return bytes;
}

static int state(int argc, char **argv) {
    if (argc < 8) {
        fprintf(stderr, "usage: fmi3_host state LIBRARY RESOURCE_PATH TOKEN H N M STATE_FILE ARG...\n");
        return 1;
    }
    const char *library = argv[1];
    state_resources = argv[2];
    state_token = argv[3];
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
            outputs[n_outputs++] = (fmi3ValueReference)vr;
        } else if (a[0] && strchr("rieb", a[0]) && a[1] == ':' &&
                   sscanf(a + 2, "%lu=%lf", &vr, &value) == 2 && n_starts < MAX_ITEMS) {
            starts[n_starts++] = (Start){0, (fmi3ValueReference)vr, a[0], value};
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
    const char *missing = load_api(lib, &state_api);
    if (missing) {
        fprintf(stderr, "%s: missing symbol %s\n", library, missing);
        return 2;
    }

    /* 1. N steps, the state saved to STATE_FILE, the instance freed. */
    fmi3Instance first = initialized("saved");
    steps(first, "saved", h, 0, n, NULL);
    fmi3FMUState saved = NULL;
    check(state_api.get_state(first, &saved), "saved", "fmi3GetFMUState");
    size_t size = 0;
    check(state_api.state_size(first, saved, &size), "saved", "fmi3SerializedFMUStateSize");
    unsigned char *bytes = malloc(size ? size : 1);
    if (!bytes) return 1;
    check(state_api.serialize(first, saved, bytes, size), "saved", "fmi3SerializeFMUState");
    check(state_api.free_state(first, &saved), "saved", "fmi3FreeFMUState");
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
    fmi3Instance second = fresh("restored");
    fmi3FMUState restored = NULL;
    check(state_api.deserialize(second, bytes, size, &restored), "restored",
          "fmi3DeserializeFMUState");
    free(bytes);
    check(state_api.set_state(second, restored), "restored", "fmi3SetFMUState");
    check(state_api.free_state(second, &restored), "restored", "fmi3FreeFMUState");
    steps(second, "restored", h, n, m, "restored");
    end(second, "restored");

    /* 3. N + M steps uninterrupted. */
    fmi3Instance third = initialized("uninterrupted");
    steps(third, "uninterrupted", h, 0, n + m, "uninterrupted");
    end(third, "uninterrupted");
    return 0;
}

int main(int argc, char **argv) {
    if (argc >= 4 && strcmp(argv[1], "master") == 0 && argc == 4) return master(argv[2], argv[3]);
    if (argc >= 2 && (strcmp(argv[1], "threads") == 0 || strcmp(argv[1], "sequential") == 0))
        return threaded(strcmp(argv[1], "threads") == 0, argc - 1, argv + 1);
    if (argc >= 2 && strcmp(argv[1], "state") == 0) return state(argc - 1, argv + 1);
    fprintf(stderr, "usage: %s master SYSTEM_FILE OUTPUT_CSV\n"
                    "       %s threads|sequential STEPS H INSTANCE...\n"
                    "       %s state LIBRARY RESOURCE_PATH TOKEN H N M STATE_FILE ARG...\n",
            argv[0], argv[0], argv[0]);
    return 1;
}
