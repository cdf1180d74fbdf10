/*
 * Finding and starting a Python runtime for the FMU's model (see python_runtime.h).
 *
 * Build-time definitions (strings, optional): PYFMU_BUILD_LIBPYTHON, the libpython of the
 * Python that built the FMU, and PYFMU_BUILD_HOME, its prefix (where its standard library is).
 *
 * This file is the POSIX runtime layer (Linux); python_runtime_win.c is the Windows one.
 */
#ifndef _WIN32
#ifndef _GNU_SOURCE
#define _GNU_SOURCE
#endif
#include "python_runtime.h"

#include <dirent.h>
#include <dlfcn.h>
#include <fcntl.h>
#include <limits.h>
#include <link.h>
#include <pthread.h>
#include <semaphore.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#define PYFMU_ENV "PYFMU_PYTHON"
#define OLDEST_MINOR 10 /* CPython 3.10 */
#define NEWEST_MINOR 20 /* the newest 3.X looked for by soname */

PythonApi py;

typedef struct {
    char origin[96];          /* how it was found, for the messages */
    char libpython[PATH_MAX]; /* the shared library */
    char home[PATH_MAX];      /* the prefix whose lib/python3.X holds the standard library */
    char search_path[2 * PATH_MAX + 2]; /* embedded runtimes: sys.path, else empty */
    int minor;                /* X of 3.X */
} Candidate;

typedef struct {
    char text[8192];
    size_t used;
} Notes;

static void note(Notes *notes, const char *format, ...) {
    if (notes->used >= sizeof notes->text - 1) return;
    va_list args;
    va_start(args, format);
    int n = vsnprintf(notes->text + notes->used, sizeof notes->text - notes->used, format, args);
    va_end(args);
    if (n > 0) notes->used += (size_t)n < sizeof notes->text - notes->used ? (size_t)n : sizeof notes->text - notes->used - 1;
}

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static void parent_dir(char *path) {
    char *slash = strrchr(path, '/');
    if (slash && slash != path) *slash = '\0';
    else if (slash) slash[1] = '\0';
}

/* 3.X from a file name such as libpython3.12.so.1.0 or python3.12; 0 if none. */
static int minor_from_name(const char *path, const char *stem) {
    const char *base = strrchr(path, '/');
    base = base ? base + 1 : path;
    size_t n = strlen(stem);
    if (strncmp(base, stem, n) != 0 || strncmp(base + n, "3.", 2) != 0) return 0;
    return atoi(base + n + 2);
}

/* The prefix at or above ``dir`` (up to three levels) whose lib/python3.X has the modules the
 * interpreter imports while it starts: a home that lacks them makes Python abort. */
static int find_home(const char *dir, int minor, char *home) {
    char at[PATH_MAX], probe[PATH_MAX + 64];
    snprintf(at, sizeof at, "%s", dir);
    for (int level = 0; level < 4; ++level) {
        snprintf(probe, sizeof probe, "%s/lib/python3.%d/encodings/__init__.py", at, minor);
        int encodings = is_file(probe);
        snprintf(probe, sizeof probe, "%s/lib/python3.%d/os.py", at, minor);
        if (encodings && is_file(probe)) {
            snprintf(home, PATH_MAX, "%s", at);
            return 1;
        }
        if (strcmp(at, "/") == 0) break;
        parent_dir(at);
    }
    return 0;
}

static int from_libpython(Candidate *c, const char *path, const char *origin, Notes *notes) {
    memset(c, 0, sizeof *c);
    snprintf(c->origin, sizeof c->origin, "%s", origin);
    c->minor = minor_from_name(path, "libpython");
    if (!c->minor) {
        note(notes, "  %s: %s is not a libpython3.X\n", origin, path);
        return 0;
    }
    if (!is_file(path)) {
        note(notes, "  %s: %s does not exist\n", origin, path);
        return 0;
    }
    if (!realpath(path, c->libpython)) snprintf(c->libpython, sizeof c->libpython, "%s", path);
    char dir[PATH_MAX];
    snprintf(dir, sizeof dir, "%s", c->libpython);
    parent_dir(dir);
    if (!find_home(dir, c->minor, c->home)) {
        note(notes, "  %s: %s has no standard library of Python 3.%d at or above %s\n", origin,
             c->libpython, c->minor, dir);
        return 0;
    }
    return 1;
}

/* The libpython3.X of a prefix: in lib/ or in a multiarch folder below it (Debian). */
static int libpython_of_prefix(const char *prefix, int minor, char *out) {
    snprintf(out, PATH_MAX, "%.4000s/lib/libpython3.%d.so.1.0", prefix, minor);
    if (is_file(out)) return 1;
    char lib[PATH_MAX];
    snprintf(lib, sizeof lib, "%.4000s/lib", prefix);
    DIR *d = opendir(lib);
    if (!d) return 0;
    int found = 0;
    for (struct dirent *e; !found && (e = readdir(d));) {
        if (e->d_name[0] == '.') continue;
        snprintf(out, PATH_MAX, "%.1900s/%.255s/libpython3.%d.so.1.0", lib, e->d_name, minor);
        found = is_file(out);
    }
    closedir(d);
    return found;
}

static int from_executable(Candidate *c, const char *exe, const char *origin, Notes *notes) {
    char real[PATH_MAX];
    if (!realpath(exe, real)) {
        note(notes, "  %s: %s does not exist\n", origin, exe);
        return 0;
    }
    char prefix[PATH_MAX];
    snprintf(prefix, sizeof prefix, "%s", real);
    parent_dir(prefix); /* .../bin */
    parent_dir(prefix); /* the prefix */
    int minor = minor_from_name(real, "python");
    for (int m = minor ? minor : NEWEST_MINOR; m >= (minor ? minor : OLDEST_MINOR); --m) {
        char lib[PATH_MAX];
        if (libpython_of_prefix(prefix, m, lib)) return from_libpython(c, lib, origin, notes);
    }
    char version[16] = "3.X";
    if (minor) snprintf(version, sizeof version, "3.%d", minor);
    note(notes, "  %s: %s (%s) has no shared libpython%s under %s/lib\n", origin, exe, real,
         version, prefix);
    return 0;
}

static int from_embedded(Candidate *c, const char *resources_dir, Notes *notes) {
    char dir[PATH_MAX];
    snprintf(dir, sizeof dir, "%s/python", resources_dir ? resources_dir : "");
    DIR *d = resources_dir ? opendir(dir) : NULL;
    if (!d) {
        note(notes, "  embedded: this FMU has none (no %s)\n", dir);
        return 0;
    }
    memset(c, 0, sizeof *c);
    snprintf(c->origin, sizeof c->origin, "embedded in the FMU");
    for (struct dirent *e; (e = readdir(d));)
        if (minor_from_name(e->d_name, "libpython")) {
            c->minor = minor_from_name(e->d_name, "libpython");
            snprintf(c->libpython, sizeof c->libpython, "%.3800s/%.255s", dir, e->d_name);
        }
    closedir(d);
    char zip[PATH_MAX + 32];
    snprintf(zip, sizeof zip, "%s/python3%d.zip", dir, c->minor);
    if (!c->minor || !is_file(zip)) {
        note(notes, "  embedded: %s lacks a libpython3.X or its python3X.zip\n", dir);
        return 0;
    }
    snprintf(c->home, sizeof c->home, "%s", dir);
    snprintf(c->search_path, sizeof c->search_path, "%.4000s:%.4000s/lib-dynload", zip, dir);
    return 1;
}

/* The PATH folders that were not searched, for the message that names the runtime in use. */
static char path_skipped[2048];

static void note_skipped(const char *format, const char *dir, const char *why) {
    size_t used = strlen(path_skipped);
    if (used >= sizeof path_skipped - 1) return;
    snprintf(path_skipped + used, sizeof path_skipped - used, "%s", used ? ", " : "");
    used = strlen(path_skipped);
    snprintf(path_skipped + used, sizeof path_skipped - used, format, dir, why);
}

static int from_path(Candidate *c, Notes *notes) {
    const char *path = getenv("PATH");
    if (!path || !*path) {
        note(notes, "  PATH: not set\n");
        return 0;
    }
    char dirs[8192];
    snprintf(dirs, sizeof dirs, "%s", path);
    char *save = NULL;
    for (char *dir = strtok_r(dirs, ":", &save); dir; dir = strtok_r(NULL, ":", &save)) {
        /* A relative folder names whatever the current directory holds, and a folder that its
         * group or others may write to can hold anyone's python3: neither is searched. */
        struct stat st;
        const char *why = dir[0] != '/' ? "a relative folder"
                          : stat(dir, &st) == 0 && (st.st_mode & (S_IWGRP | S_IWOTH))
                              ? "writable by its group or by others"
                              : NULL;
        if (why) {
            note(notes, dir[0] != '/' ? "  PATH: skipped '%s': %s\n" : "  PATH: skipped %s: %s\n",
                 dir, why);
            note_skipped(dir[0] != '/' ? "'%s' (%s)" : "%s (%s)", dir, why);
            continue;
        }
        char exe[PATH_MAX];
        snprintf(exe, sizeof exe, "%.4000s/python3", dir);
        if (access(exe, X_OK) == 0) return from_executable(c, exe, "python3 on PATH", notes);
    }
    note(notes, "  PATH: no python3 in %s\n", path);
    return 0;
}

static int from_soname(Candidate *c, int minor, Notes *notes) {
    char soname[64];
    snprintf(soname, sizeof soname, "libpython3.%d.so.1.0", minor);
    void *lib = dlopen(soname, RTLD_LAZY | RTLD_LOCAL);
    if (!lib) return 0; /* not on the loader's path: said once by the caller */
    struct link_map *map = NULL;
    char path[PATH_MAX] = "";
    if (dlinfo(lib, RTLD_DI_LINKMAP, &map) == 0 && map && map->l_name)
        snprintf(path, sizeof path, "%s", map->l_name);
    dlclose(lib);
    char origin[96];
    snprintf(origin, sizeof origin, "%s found by the dynamic linker", soname);
    return from_libpython(c, path, origin, notes);
}

/* --- starting one ------------------------------------------------------------------------- */
static int resolve(void *handle, char *why, size_t n) {
#define PYFMU_RESOLVE(ret, name, params)                                                      \
    py.name = (ret(*) params)dlsym(handle, #name);                                            \
    if (!py.name) {                                                                           \
        snprintf(why, n, "it lacks %s", #name);                                               \
        return 0;                                                                             \
    }
    PYFMU_PY_FUNCTIONS(PYFMU_RESOLVE)
#undef PYFMU_RESOLVE
    py.None = (PyObject *)dlsym(handle, "_Py_NoneStruct");
    if (!py.None) {
        snprintf(why, n, "it lacks _Py_NoneStruct");
        return 0;
    }
    return 1;
}

static int set_flag(void *handle, const char *name) {
    int *flag = (int *)dlsym(handle, name);
    if (flag) *flag = 1;
    return flag != NULL;
}

/* Start an interpreter in a runtime whose API is resolved: isolated, no site-packages, no
 * signal handlers (the host owns them), the host's locale left alone; then release the GIL. */
static int initialize(void *handle, const Candidate *c, char *why, size_t n) {
    static wchar_t *home, *search_path; /* Python keeps pointers to them */
    const char *flags[] = {"Py_IsolatedFlag", "Py_NoSiteFlag", "Py_IgnoreEnvironmentFlag",
                           "Py_NoUserSiteDirectory", "Py_DontWriteBytecodeFlag"};
    for (size_t i = 0; i < sizeof flags / sizeof *flags; ++i)
        if (!set_flag(handle, flags[i])) {
            snprintf(why, n, "it lacks %s", flags[i]);
            return 0;
        }
    _Alignas(16) unsigned char preconfig[512]; /* PyPreConfig is 40 bytes in 3.8-3.13 */
    py.PyPreConfig_InitIsolatedConfig(preconfig);
    PyStatus status = py.Py_PreInitialize(preconfig);
    if (status.type != 0) {
        snprintf(why, n, "pre-initialization failed in %s: %s", status.func ? status.func : "?",
                 status.err_msg ? status.err_msg : "?");
        return 0;
    }
    home = py.Py_DecodeLocale(c->home, NULL);
    if (!home) {
        snprintf(why, n, "cannot decode its home %.400s", c->home);
        return 0;
    }
    py.Py_SetPythonHome(home);
    if (c->search_path[0]) {
        search_path = py.Py_DecodeLocale(c->search_path, NULL);
        if (!search_path) {
            snprintf(why, n, "cannot decode its path %.400s", c->search_path);
            return 0;
        }
        py.Py_SetPath(search_path);
    }
    py.Py_InitializeEx(0);
    py.PyEval_SaveThread();
    return 1;
}

/* An embedded runtime's lib/ holds the libraries beyond glibc that its extension modules need
 * (libuuid for _uuid, say): loaded first, they satisfy those modules' dependencies by soname. */
static void preload_libraries(const char *home) {
    char dir[PATH_MAX];
    snprintf(dir, sizeof dir, "%.4000s/lib", home);
    DIR *d = opendir(dir);
    if (!d) return;
    for (struct dirent *e; (e = readdir(d));) {
        if (e->d_name[0] == '.') continue;
        char path[PATH_MAX + 256];
        snprintf(path, sizeof path, "%s/%.255s", dir, e->d_name);
        dlopen(path, RTLD_NOW | RTLD_GLOBAL); /* a failure shows when the module is imported */
    }
    closedir(d);
}

/* Load and start a candidate. Python aborts the process if it cannot start, so a candidate
 * is tried only once its home was found complete (see find_home). */
static int try_candidate(const Candidate *c, Notes *notes) {
    char why[512] = "";
    if (c->minor < OLDEST_MINOR) {
        note(notes, "  %s: %s is Python 3.%d; 3.%d or newer is needed\n", c->origin,
             c->libpython, c->minor, OLDEST_MINOR);
        return 0;
    }
    if (c->search_path[0]) preload_libraries(c->home);
    void *handle = dlopen(c->libpython, RTLD_NOW | RTLD_GLOBAL);
    if (!handle) {
        note(notes, "  %s: cannot load %s: %s\n", c->origin, c->libpython, dlerror());
        return 0;
    }
    if (!resolve(handle, why, sizeof why)) {
        note(notes, "  %s: %s: %s\n", c->origin, c->libpython, why);
        return 0;
    }
    if (!initialize(handle, c, why, sizeof why)) {
        note(notes, "  %s: %s: %s\n", c->origin, c->libpython, why);
        return 0;
    }
    return 1;
}

static char started_with[8192];
/* Where the front end that started Python says which one it is, for the front ends of the other
 * FMUs in the process. */
#define RUNTIME_NOTE "_pyfmu_runtime"

static const char *version(void) {
    static char text[32];
    snprintf(text, sizeof text, "%s", py.Py_GetVersion());
    text[strcspn(text, " ")] = '\0';
    return text;
}

/* Say which runtime was started, here and (as sys._pyfmu_runtime) to the other front ends. */
static void describe(const Candidate *c) {
    snprintf(started_with, sizeof started_with, "Python %s from %s (%.3000s, home %.3000s)%s%.1900s",
             version(), c->origin, c->libpython, c->home,
             path_skipped[0] ? "; PATH folders skipped: " : "", path_skipped);
    PyGILState_STATE gil = py.PyGILState_Ensure();
    PyObject *text = py.PyUnicode_FromString(started_with);
    if (!text || py.PySys_SetObject(RUNTIME_NOTE, text) != 0) py.PyErr_Clear();
    if (text) py.Py_DecRef(text);
    py.PyGILState_Release(gil);
}

/* A running interpreter: the host's, or the one another FMU's front end started. */
static void describe_running(void) {
    PyGILState_STATE gil = py.PyGILState_Ensure();
    PyObject *note = py.PySys_GetObject(RUNTIME_NOTE); /* borrowed */
    const char *text = note ? py.PyUnicode_AsUTF8AndSize(note, NULL) : NULL;
    if (text)
        snprintf(started_with, sizeof started_with, "%.7000s, started by another FMU in this "
                 "process", text);
    else
        snprintf(started_with, sizeof started_with, "Python %s of the host process", version());
    py.PyErr_Clear();
    py.PyGILState_Release(gil);
}

/* A runtime already in the process: the host's (a Python host), another FMU's, or a
 * preloaded libpython that nobody started yet. */
static int use_present(Notes *notes) {
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) return 0;
    char why[512];
    if (!resolve(RTLD_DEFAULT, why, sizeof why)) {
        note(notes, "  this process: its Python runtime is unusable: %s\n", why);
        return -1;
    }
    if (py.Py_IsInitialized()) {
        describe_running();
        return 1;
    }
    Dl_info info;
    Candidate c;
    if (!dladdr((void *)py.Py_IsInitialized, &info) || !info.dli_fname ||
        !from_libpython(&c, info.dli_fname, "preloaded in the host", notes))
        return -1;
    if (!initialize(RTLD_DEFAULT, &c, why, sizeof why)) {
        note(notes, "  preloaded: %s\n", why);
        return -1;
    }
    describe(&c);
    return 1;
}

static int search_and_start(const char *resources_dir, Notes *notes) {
    Candidate c;
    const char *named = getenv(PYFMU_ENV);
    if (named && *named) { /* the user's choice is final: no silent fallback */
        int ok = minor_from_name(named, "libpython")
                     ? from_libpython(&c, named, PYFMU_ENV, notes)
                     : from_executable(&c, named, PYFMU_ENV, notes);
        return ok && try_candidate(&c, notes) ? (describe(&c), 1) : 0;
    }
    if (from_embedded(&c, resources_dir, notes) && try_candidate(&c, notes)) return describe(&c), 1;
#if defined(PYFMU_BUILD_LIBPYTHON)
    if (from_libpython(&c, PYFMU_BUILD_LIBPYTHON, "the Python that built the FMU", notes) &&
        try_candidate(&c, notes))
        return describe(&c), 1;
#endif
    if (from_path(&c, notes) && try_candidate(&c, notes)) return describe(&c), 1;
    int any = 0;
    for (int minor = NEWEST_MINOR; minor >= OLDEST_MINOR; --minor) {
        size_t before = notes->used;
        if (from_soname(&c, minor, notes)) {
            any = 1;
            if (try_candidate(&c, notes)) return describe(&c), 1;
        }
        any |= notes->used != before;
    }
    if (!any)
        note(notes, "  dynamic linker: finds no libpython3.X.so.1.0 (X from %d down to %d)\n",
             NEWEST_MINOR, OLDEST_MINOR);
    return 0;
}

/* Threads and the front ends of other FMUs in this process (each a binary of its own, with its
 * own statics) must not start Python twice: a named semaphore, unique to the process, makes
 * them take turns. */
static sem_t *process_lock(char *name, size_t n) {
    snprintf(name, n, "/pyfmu-start-%ld", (long)getpid());
    sem_t *sem = sem_open(name, O_CREAT, 0600, 1);
    if (sem == SEM_FAILED) return NULL;
    while (sem_wait(sem) != 0) {
    }
    return sem;
}

static char left_name[64]; /* the semaphore's name, left after a failed start */

__attribute__((destructor)) static void forget_lock(void) {
    if (left_name[0]) sem_unlink(left_name);
}

static pthread_mutex_t mutex = PTHREAD_MUTEX_INITIALIZER;
static int outcome; /* 0 not tried, 1 ready, -1 failed */
static char failure[sizeof((Notes *)0)->text + 512];

static void start_once(const char *resources_dir) {
    char name[64];
    sem_t *sem = process_lock(name, sizeof name);
    Notes notes = {.used = 0};
    notes.text[0] = '\0';
    int present = use_present(&notes);
    int ok = present == 1 || (present == 0 && search_and_start(resources_dir, &notes));
    if (sem) {
        /* Removed once Python runs. After a failure the name stays while this binary is
         * loaded, so that a later front end cannot make a second semaphore while a third still
         * waits on this one (both would start a Python); it goes when the binary is unloaded or
         * the process ends (forget_lock). */
        if (ok) sem_unlink(name);
        else snprintf(left_name, sizeof left_name, "%s", name);
        sem_post(sem);
        sem_close(sem);
    }
    outcome = ok ? 1 : -1;
    const char *named = getenv(PYFMU_ENV);
    if (!ok && named && *named)
        snprintf(failure, sizeof failure,
                 "the Python that %s names is not usable:\n%sWhat to do: set %s to the python "
                 "executable or the libpython3.X.so.1.0 of a CPython 3.%d+ that has its standard "
                 "library, or unset it to let the FMU search.",
                 PYFMU_ENV, notes.text, PYFMU_ENV, OLDEST_MINOR);
    else if (!ok)
        snprintf(failure, sizeof failure,
                 "no usable Python runtime (CPython 3.%d or newer with a shared libpython) was "
                 "found. Tried, in order:\n%sWhat to do: install a CPython 3.%d+ with its "
                 "shared library, set %s to its python executable or libpython, or use an FMU "
                 "built with 'cdpr-cosim build --embed-python'.",
                 OLDEST_MINOR, notes.text, OLDEST_MINOR, PYFMU_ENV);
}

int python_runtime_start(const char *resources_dir, const char **message) {
    pthread_mutex_lock(&mutex);
    if (outcome == 0) start_once(resources_dir);
    pthread_mutex_unlock(&mutex);
    *message = outcome == 1 ? started_with : failure;
    return outcome == 1;
}

#endif /* !_WIN32 */
