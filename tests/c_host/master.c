/*
 * A minimal FMI 2.0 co-simulation master in C, for the tests: a host with no Python in it.
 *
 * It loads FMUs with dlopen (LoadLibrary in its Windows build), sets start values, initializes them, and couples them with Jacobi
 * steps: at each communication point t_k = t0 + k h every FMU gets its connected inputs from
 * the outputs read after the previous step, then every FMU steps, then the outputs are read.
 * After initialization the outputs are read and propagated once, FMU by FMU in file order (so
 * the first step starts from consistent values, as libcosim and fmu-manipulation-toolbox's
 * container do). It knows nothing about the models it runs.
 *
 * usage: master SYSTEM_FILE OUTPUT_CSV
 *
 * SYSTEM_FILE has one directive per line (whitespace separated; names without spaces):
 *   fmu NAME LIBRARY RESOURCE_URI GUID
 *   real NAME VR VALUE          start value of a Real (likewise: integer NAME VR VALUE,
 *                               boolean NAME VR 0|1)
 *   connect SOURCE VR TARGET VR Real output -> Real input
 *   record NAME VR LABEL        a column of OUTPUT_CSV, read after every step
 *   run T0 H N                  N steps of size H from T0
 *   logging                     instantiate the FMUs that follow with loggingOn = fmi2True
 *
 * Exit codes: 0 done; 1 usage or system file; 2 a library; 3 an FMI call failed.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#include "dl_compat.h" /* dlopen: LoadLibraryEx in the Windows build */

#define MAX_FMUS 16
#define MAX_ITEMS 4096

typedef struct {
    char name[128];
    void *lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2DoStepTYPE *do_step;
    fmi2GetRealTYPE *get_real;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
} Fmu;

typedef struct { int fmu; fmi2ValueReference vr; char kind; double value; } Start;
typedef struct { int src; fmi2ValueReference src_vr; int dst; fmi2ValueReference dst_vr; double value; } Link;
typedef struct { int fmu; fmi2ValueReference vr; char label[128]; } Column;

static Fmu fmus[MAX_FMUS];
static int n_fmus;
static Start starts[MAX_ITEMS];
static int n_starts;
static Link links[MAX_ITEMS];
static int n_links;
static Column columns[MAX_ITEMS];
static int n_columns;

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

static int find(const char *name) {
    for (int i = 0; i < n_fmus; ++i)
        if (strcmp(fmus[i].name, name) == 0) return i;
    fprintf(stderr, "unknown FMU instance %s\n", name);
    exit(1);
}

#define LOAD(f, field, symbol)                                                               \
    (f)->field = dlsym((f)->lib, symbol);                                                    \
    if (!(f)->field) {                                                                       \
        fprintf(stderr, "%s: missing symbol %s\n", (f)->name, symbol);                       \
        exit(2);                                                                             \
    }

#define CALL(f, expr, what)                                                                  \
    if ((expr) > fmi2Warning) {                                                              \
        fprintf(stderr, "%s: %s failed\n", (f)->name, what);                                 \
        return 3;                                                                            \
    }

static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
static fmi2Boolean logging_on = fmi2False;

static void add_fmu(const char *name, const char *library, const char *uri, const char *guid) {
    Fmu *f = &fmus[n_fmus++];
    snprintf(f->name, sizeof f->name, "%s", name);
    f->lib = dlopen(library, RTLD_NOW | RTLD_LOCAL);
    if (!f->lib) {
        fprintf(stderr, "dlopen %s failed: %s\n", library, dlerror());
        exit(2);
    }
    LOAD(f, instantiate, "fmi2Instantiate")
    LOAD(f, setup, "fmi2SetupExperiment")
    LOAD(f, enter_init, "fmi2EnterInitializationMode")
    LOAD(f, exit_init, "fmi2ExitInitializationMode")
    LOAD(f, do_step, "fmi2DoStep")
    LOAD(f, get_real, "fmi2GetReal")
    LOAD(f, set_real, "fmi2SetReal")
    LOAD(f, set_integer, "fmi2SetInteger")
    LOAD(f, set_boolean, "fmi2SetBoolean")
    LOAD(f, terminate, "fmi2Terminate")
    LOAD(f, free_instance, "fmi2FreeInstance")
    f->c = f->instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False, logging_on);
    if (!f->c) {
        fprintf(stderr, "%s: fmi2Instantiate failed\n", name);
        exit(3);
    }
}

static int read_outputs(int only) {
    for (int i = 0; i < n_links; ++i) {
        Link *l = &links[i];
        if (only >= 0 && l->src != only) continue;
        CALL(&fmus[l->src], fmus[l->src].get_real(fmus[l->src].c, &l->src_vr, 1, &l->value),
             "fmi2GetReal")
    }
    return 0;
}

static int write_inputs(int fmu) {
    for (int i = 0; i < n_links; ++i) {
        Link *l = &links[i];
        if (l->dst != fmu) continue;
        CALL(&fmus[fmu], fmus[fmu].set_real(fmus[fmu].c, &l->dst_vr, 1, &l->value), "fmi2SetReal")
    }
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s SYSTEM_FILE OUTPUT_CSV\n", argv[0]);
        return 1;
    }
    FILE *in = fopen(argv[1], "r");
    if (!in) {
        perror(argv[1]);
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
                    strcmp(kind, "boolean") == 0) &&
                   sscanf(line, "%*s %1023s %1023s %1023s", a, b, e) == 3) {
            Start *s = &starts[n_starts++];
            s->fmu = find(a);
            s->vr = (fmi2ValueReference)strtoul(b, NULL, 10);
            s->kind = kind[0];
            s->value = strtod(e, NULL);
        } else if (strcmp(kind, "connect") == 0 &&
                   sscanf(line, "%*s %1023s %1023s %1023s %1023s", a, b, d, e) == 4) {
            Link *l = &links[n_links++];
            l->src = find(a);
            l->src_vr = (fmi2ValueReference)strtoul(b, NULL, 10);
            l->dst = find(d);
            l->dst_vr = (fmi2ValueReference)strtoul(e, NULL, 10);
        } else if (strcmp(kind, "record") == 0 &&
                   sscanf(line, "%*s %1023s %1023s %127s", a, b, d) == 3) {
            Column *col = &columns[n_columns++];
            col->fmu = find(a);
            col->vr = (fmi2ValueReference)strtoul(b, NULL, 10);
            snprintf(col->label, sizeof col->label, "%s", d);
        } else if (strcmp(kind, "logging") == 0) {
            logging_on = fmi2True;
        } else if (strcmp(kind, "run") == 0 && sscanf(line, "%*s %lf %lf %ld", &t0, &h, &n) == 3) {
        } else {
            fprintf(stderr, "%s: cannot read line: %s", argv[1], line);
            return 1;
        }
    }
    fclose(in);
    if (n_fmus == 0 || n <= 0 || h <= 0.0) {
        fprintf(stderr, "%s: needs at least one fmu line and a run line with N > 0, H > 0\n", argv[1]);
        return 1;
    }

    for (int i = 0; i < n_starts; ++i) {
        Start *s = &starts[i];
        Fmu *f = &fmus[s->fmu];
        if (s->kind == 'r') {
            CALL(f, f->set_real(f->c, &s->vr, 1, &s->value), "fmi2SetReal")
        } else if (s->kind == 'i') {
            fmi2Integer v = (fmi2Integer)s->value;
            CALL(f, f->set_integer(f->c, &s->vr, 1, &v), "fmi2SetInteger")
        } else {
            fmi2Boolean v = s->value != 0.0;
            CALL(f, f->set_boolean(f->c, &s->vr, 1, &v), "fmi2SetBoolean")
        }
    }
    for (int i = 0; i < n_fmus; ++i) {
        Fmu *f = &fmus[i];
        CALL(f, f->setup(f->c, fmi2False, 0.0, t0, fmi2False, 0.0), "fmi2SetupExperiment")
        CALL(f, f->enter_init(f->c), "fmi2EnterInitializationMode")
        CALL(f, f->exit_init(f->c), "fmi2ExitInitializationMode")
    }
    if (read_outputs(-1)) return 3;
    for (int i = 0; i < n_fmus; ++i) /* propagate once, in order: consistent values at t0 */
        if (write_inputs(i) || read_outputs(i)) return 3;

    FILE *out = fopen(argv[2], "w");
    if (!out) {
        perror(argv[2]);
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
            if (fmus[i].do_step(fmus[i].c, t, h, fmi2True) > fmi2Warning) {
                fprintf(stderr, "%s: fmi2DoStep at t = %.17g s failed\n", fmus[i].name, t);
                fclose(out);
                return 3;
            }
        }
        if (read_outputs(-1)) return 3;
        fprintf(out, "%.17g", t0 + (double)(k + 1) * h);
        for (int j = 0; j < n_columns; ++j) {
            Fmu *f = &fmus[columns[j].fmu];
            double v;
            CALL(f, f->get_real(f->c, &columns[j].vr, 1, &v), "fmi2GetReal")
            fprintf(out, ",%.17g", v);
        }
        fprintf(out, "\n");
    }
    fclose(out);
    for (int i = 0; i < n_fmus; ++i) {
        fmus[i].terminate(fmus[i].c);
        fmus[i].free_instance(fmus[i].c);
    }
    return 0;
}
