/*
 * Finding and starting a Python runtime for the FMU's model on Windows (see python_runtime.h;
 * python_runtime.c is the POSIX layer, and this file compiles to nothing elsewhere).
 *
 * Paths are wide-character strings throughout (a user folder may have any name); the messages
 * are UTF-8. A Python is always loaded by its full path, with the folder of the DLL searched for
 * the DLLs it needs (hosts may load FMUs with LOAD_LIBRARY_SEARCH_DEFAULT_DIRS, which skips
 * PATH). The front end is linked with msvcrt while CPython uses the UCRT: memory that Python
 * allocates is freed by Python only, and no C runtime object (FILE *, a malloc'ed block) crosses
 * between them.
 *
 * The search order: the Python runtime already in the process (the host's, or another FMU's),
 * PYFMU_PYTHON (a python.exe or a python3X.dll), the Python embedded in the FMU
 * (resources/python-win64), the CPythons registered under Software\Python\PythonCore (PEP 514, the
 * user's then the machine's, newest first), the python.exe on PATH.
 */
#ifdef _WIN32
#ifndef WIN32_LEAN_AND_MEAN
#define WIN32_LEAN_AND_MEAN
#endif
#include <windows.h>

#include "python_runtime.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>
#include <wctype.h>

#define PYFMU_ENV L"PYFMU_PYTHON"
#define OLDEST_MINOR 10 /* CPython 3.10 */
#define NEWEST_MINOR 20 /* the newest python3X.dll looked for in the process */
#define WPATH 4096      /* wide characters of a path */

PythonApi py;

typedef struct {
    char origin[96];                  /* how it was found, for the messages */
    wchar_t dll[WPATH];               /* python3X.dll */
    wchar_t home[WPATH];              /* the folder that holds its standard library */
    wchar_t search_path[2 * WPATH + 2]; /* sys.path when it is a python3X.zip one, else empty */
    int minor;                        /* X of 3.X */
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

/* A wide path as UTF-8, for a message: one of four rotating buffers (the search runs under the
 * start lock, so they are not shared between threads). */
static const char *u8(const wchar_t *w) {
    static char buffers[4][3 * WPATH];
    static int next;
    char *out = buffers[next++ % 4];
    if (!WideCharToMultiByte(CP_UTF8, 0, w, -1, out, (int)sizeof buffers[0], NULL, NULL))
        snprintf(out, sizeof buffers[0], "?");
    return out;
}

static int widen(const char *utf8, wchar_t *out, size_t n) {
    return MultiByteToWideChar(CP_UTF8, 0, utf8, -1, out, (int)n) > 0;
}

static const char *last_error(void) {
    static char text[512];
    wchar_t wide[256];
    DWORD code = GetLastError();
    if (!FormatMessageW(FORMAT_MESSAGE_FROM_SYSTEM | FORMAT_MESSAGE_IGNORE_INSERTS, NULL, code, 0,
                        wide, sizeof wide / sizeof *wide, NULL))
        wide[0] = L'\0';
    size_t n = wcslen(wide);
    while (n && (wide[n - 1] == L'\n' || wide[n - 1] == L'\r' || wide[n - 1] == L' ')) wide[--n] = 0;
    snprintf(text, sizeof text, "error %lu%s%s", (unsigned long)code, n ? ": " : "", n ? u8(wide) : "");
    return text;
}

static int is_file(const wchar_t *path) {
    DWORD attributes = GetFileAttributesW(path);
    return attributes != INVALID_FILE_ATTRIBUTES && !(attributes & FILE_ATTRIBUTE_DIRECTORY);
}

static int is_dir(const wchar_t *path) {
    DWORD attributes = GetFileAttributesW(path);
    return attributes != INVALID_FILE_ATTRIBUTES && (attributes & FILE_ATTRIBUTE_DIRECTORY);
}

static void parent_dir(wchar_t *path) {
    wchar_t *slash = wcsrchr(path, L'\\'), *other = wcsrchr(path, L'/');
    if (other > slash) slash = other;
    if (slash && slash > path && slash[-1] != L':') *slash = L'\0';
    else if (slash) slash[1] = L'\0';
}

static void base_name(const wchar_t *path, const wchar_t **base) {
    const wchar_t *slash = wcsrchr(path, L'\\'), *other = wcsrchr(path, L'/');
    if (other > slash) slash = other;
    *base = slash ? slash + 1 : path;
}

/* X from python3X.dll (python3.dll, the stable-ABI forwarder, is none); 0 if none. */
static int minor_from_dll(const wchar_t *path) {
    const wchar_t *base;
    base_name(path, &base);
    if (_wcsnicmp(base, L"python3", 7) != 0) return 0;
    wchar_t *end = NULL;
    long minor = wcstol(base + 7, &end, 10);
    return end != base + 7 && _wcsicmp(end, L".dll") == 0 && minor > 0 && minor < 100 ? (int)minor : 0;
}

/* A folder's newest python3X.dll (FindFirstFileW), X >= 10: its X, and its path in out. */
static int dll_in_dir(const wchar_t *dir, wchar_t *out) {
    wchar_t pattern[WPATH + 32];
    _snwprintf(pattern, WPATH + 32, L"%.4000ls\\python3*.dll", dir);
    pattern[WPATH + 31] = 0;
    WIN32_FIND_DATAW found;
    HANDLE h = FindFirstFileW(pattern, &found);
    if (h == INVALID_HANDLE_VALUE) return 0;
    int best = 0;
    do {
        int minor = minor_from_dll(found.cFileName);
        if (minor >= OLDEST_MINOR && minor > best) {
            best = minor;
            _snwprintf(out, WPATH, L"%.3700ls\\%ls", dir, found.cFileName);
            out[WPATH - 1] = 0;
        }
    } while (FindNextFileW(h, &found));
    FindClose(h);
    return best;
}

/* Where a python3X.dll in ``dir`` finds its standard library: Lib\ with os.py and encodings\
 * (an installed CPython; Python finds it from its home), or python3X.zip beside the DLL (the
 * embeddable distribution; then the search path is that zip and the folder). A home that lacks
 * them makes Python abort, so a candidate without one is not tried. */
static int find_home(Candidate *c, const wchar_t *dir) {
    wchar_t probe[WPATH + 64];
    _snwprintf(probe, WPATH + 64, L"%.4000ls\\python3%d.zip", dir, c->minor);
    probe[WPATH + 63] = 0;
    if (is_file(probe)) {
        _snwprintf(c->home, WPATH, L"%.4000ls", dir);
        _snwprintf(c->search_path, sizeof c->search_path / sizeof *c->search_path,
                   L"%.4060ls;%.4000ls", probe, dir);
        return 1;
    }
    _snwprintf(probe, WPATH + 64, L"%.4000ls\\Lib\\encodings\\__init__.py", dir);
    probe[WPATH + 63] = 0;
    int encodings = is_file(probe);
    _snwprintf(probe, WPATH + 64, L"%.4000ls\\Lib\\os.py", dir);
    probe[WPATH + 63] = 0;
    if (encodings && is_file(probe)) {
        _snwprintf(c->home, WPATH, L"%.4000ls", dir);
        return 1;
    }
    return 0;
}

static int from_dll(Candidate *c, const wchar_t *path, const char *origin, Notes *notes) {
    memset(c, 0, sizeof *c);
    snprintf(c->origin, sizeof c->origin, "%s", origin);
    c->minor = minor_from_dll(path);
    if (!c->minor) {
        note(notes, "  %s: %s is not a python3X.dll\n", origin, u8(path));
        return 0;
    }
    if (!is_file(path)) {
        note(notes, "  %s: %s does not exist\n", origin, u8(path));
        return 0;
    }
    if (!GetFullPathNameW(path, WPATH, c->dll, NULL)) _snwprintf(c->dll, WPATH, L"%ls", path);
    c->dll[WPATH - 1] = 0;
    wchar_t dir[WPATH];
    _snwprintf(dir, WPATH, L"%ls", c->dll);
    dir[WPATH - 1] = 0;
    parent_dir(dir);
    if (!find_home(c, dir)) {
        note(notes, "  %s: %s has neither Lib\\os.py nor python3%d.zip beside it in %s\n", origin,
             u8(c->dll), c->minor, u8(dir));
        return 0;
    }
    return 1;
}

static int from_executable(Candidate *c, const wchar_t *exe, const char *origin, Notes *notes) {
    wchar_t full[WPATH], dll[WPATH];
    if (!GetFullPathNameW(exe, WPATH, full, NULL) || !is_file(full)) {
        note(notes, "  %s: %s does not exist\n", origin, u8(exe));
        return 0;
    }
    wchar_t dir[WPATH];
    _snwprintf(dir, WPATH, L"%ls", full);
    dir[WPATH - 1] = 0;
    parent_dir(dir);
    if (dll_in_dir(dir, dll)) return from_dll(c, dll, origin, notes);
    note(notes, "  %s: %s has no python3X.dll (X >= %d) beside it\n", origin, u8(full), OLDEST_MINOR);
    return 0;
}

static int from_embedded(Candidate *c, const char *resources_dir, Notes *notes) {
    wchar_t resources[WPATH], dir[WPATH], dll[WPATH];
    if (!resources_dir || !widen(resources_dir, resources, WPATH)) {
        note(notes, "  embedded: this FMU has none (no resources folder)\n");
        return 0;
    }
    _snwprintf(dir, WPATH, L"%.4000ls\\python-win64", resources);
    dir[WPATH - 1] = 0;
    for (wchar_t *p = dir; *p; ++p)
        if (*p == L'/') *p = L'\\';
    if (!is_dir(dir)) {
        note(notes, "  embedded: this FMU has none (no %s)\n", u8(dir));
        return 0;
    }
    if (!dll_in_dir(dir, dll)) {
        note(notes, "  embedded: %s lacks a python3X.dll\n", u8(dir));
        return 0;
    }
    if (!from_dll(c, dll, "embedded in the FMU", notes)) return 0;
    if (!c->search_path[0]) {
        note(notes, "  embedded: %s lacks its python3%d.zip\n", u8(dir), c->minor);
        return 0;
    }
    return 1;
}

/* The CPythons registered per PEP 514 (Software\Python\PythonCore\3.X\InstallPath), the user's
 * and then the machine's, newest first; 64-bit ones only (a tag such as 3.12-32 is skipped). */
static int from_registry(Candidate *c, Notes *notes) {
    static const struct { HKEY root; const char *name; } roots[] = {
        {HKEY_CURRENT_USER, "HKEY_CURRENT_USER"}, {HKEY_LOCAL_MACHINE, "HKEY_LOCAL_MACHINE"}};
    int any = 0;
    for (size_t r = 0; r < sizeof roots / sizeof *roots; ++r) {
        HKEY core;
        if (RegOpenKeyExW(roots[r].root, L"Software\\Python\\PythonCore", 0,
                          KEY_READ | KEY_WOW64_64KEY, &core) != ERROR_SUCCESS)
            continue;
        wchar_t tags[32][64];
        int minors[32], n = 0;
        wchar_t tag[64];
        for (DWORD i = 0; n < 32; ++i) {
            DWORD length = sizeof tag / sizeof *tag;
            if (RegEnumKeyExW(core, i, tag, &length, NULL, NULL, NULL, NULL) != ERROR_SUCCESS) break;
            wchar_t *end = NULL;
            long minor = wcsncmp(tag, L"3.", 2) == 0 ? wcstol(tag + 2, &end, 10) : 0;
            if (minor <= 0 || !end || *end) {
                note(notes, "  registry %s\\Software\\Python\\PythonCore\\%s: skipped (not a "
                     "64-bit CPython 3.X)\n", roots[r].name, u8(tag));
                continue;
            }
            wcscpy(tags[n], tag);
            minors[n++] = (int)minor;
        }
        for (int done = 0; done < n; ++done) { /* newest first */
            int best = -1;
            for (int i = 0; i < n; ++i)
                if (minors[i] && (best < 0 || minors[i] > minors[best])) best = i;
            if (best < 0) break;
            any = 1;
            char origin[96];
            snprintf(origin, sizeof origin, "registry %s Python %s", roots[r].name, u8(tags[best]));
            wchar_t sub[128], install[WPATH], dll[WPATH];
            _snwprintf(sub, 128, L"%ls\\InstallPath", tags[best]);
            sub[127] = 0;
            DWORD size = sizeof install;
            if (RegGetValueW(core, sub, NULL, RRF_RT_REG_SZ, NULL, install, &size) != ERROR_SUCCESS) {
                note(notes, "  %s: no InstallPath\n", origin);
            } else {
                size_t len = wcslen(install);
                while (len && (install[len - 1] == L'\\' || install[len - 1] == L'/')) install[--len] = 0;
                _snwprintf(dll, WPATH, L"%.4000ls\\python3%d.dll", install, minors[best]);
                dll[WPATH - 1] = 0;
                if (from_dll(c, dll, origin, notes)) {
                    RegCloseKey(core);
                    return 1;
                }
            }
            minors[best] = 0;
        }
        RegCloseKey(core);
    }
    if (!any) note(notes, "  registry: no CPython registered under Software\\Python\\PythonCore\n");
    return 0;
}

static int from_path(Candidate *c, Notes *notes) {
    static wchar_t path[32768];
    DWORD n = GetEnvironmentVariableW(L"PATH", path, sizeof path / sizeof *path);
    if (n >= sizeof path / sizeof *path) {
        note(notes, "  PATH: longer than 32767 characters, not searched\n");
        return 0;
    }
    if (n == 0) {
        note(notes, "  PATH: not set\n");
        return 0;
    }
    for (wchar_t *dir = path, *next; dir; dir = next) {
        next = wcschr(dir, L';');
        if (next) *next++ = L'\0';
        if (!*dir) continue;
        /* A relative folder names whatever the current directory holds: not searched. Nor is
         * WindowsApps, whose python.exe is the Store's installer alias, not a Python. */
        int absolute = (iswalpha(dir[0]) && dir[1] == L':' && (dir[2] == L'\\' || dir[2] == L'/')) ||
                       (dir[0] == L'\\' && dir[1] == L'\\');
        if (!absolute) {
            note(notes, "  PATH: skipped '%s': a relative folder\n", u8(dir));
            continue;
        }
        if (wcsstr(dir, L"\\WindowsApps")) {
            note(notes, "  PATH: skipped %s: its python.exe is an installer alias\n", u8(dir));
            continue;
        }
        wchar_t exe[WPATH];
        _snwprintf(exe, WPATH, L"%.4000ls\\python.exe", dir);
        exe[WPATH - 1] = 0;
        if (is_file(exe)) return from_executable(c, exe, "python.exe on PATH", notes);
    }
    GetEnvironmentVariableW(L"PATH", path, sizeof path / sizeof *path);
    note(notes, "  PATH: no python.exe in %s\n", u8(path));
    return 0;
}

/* --- starting one ------------------------------------------------------------------------- */
/* GetProcAddress returns a FARPROC: through void (*)(void), which matches any function type. */
typedef void (*AnyFunction)(void);

static int resolve(HMODULE handle, char *why, size_t n) {
#define PYFMU_RESOLVE(ret, name, params)                                                      \
    py.name = (ret(*) params)(AnyFunction)GetProcAddress(handle, #name);                      \
    if (!py.name) {                                                                           \
        snprintf(why, n, "it lacks %s", #name);                                               \
        return 0;                                                                             \
    }
    PYFMU_PY_FUNCTIONS(PYFMU_RESOLVE)
#undef PYFMU_RESOLVE
    py.None = (PyObject *)(void *)GetProcAddress(handle, "_Py_NoneStruct");
    if (!py.None) {
        snprintf(why, n, "it lacks _Py_NoneStruct");
        return 0;
    }
    return 1;
}

static int set_flag(HMODULE handle, const char *name) {
    int *flag = (int *)(void *)GetProcAddress(handle, name);
    if (flag) *flag = 1;
    return flag != NULL;
}

/* Start an interpreter in a runtime whose API is resolved: isolated, no site-packages, no
 * signal handlers (the host owns them); then release the GIL. The home and search path are
 * wide strings already (no Py_DecodeLocale, whose result would be Python's memory). */
static int initialize(HMODULE handle, const Candidate *c, char *why, size_t n) {
    static wchar_t home[WPATH], search_path[2 * WPATH + 2]; /* Python keeps pointers to them */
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
    wcscpy(home, c->home);
    py.Py_SetPythonHome(home);
    if (c->search_path[0]) {
        wcscpy(search_path, c->search_path);
        py.Py_SetPath(search_path);
    }
    py.Py_InitializeEx(0);
    py.PyEval_SaveThread();
    return 1;
}

/* Load and start a candidate, by its full path; the DLLs it needs come from its own folder
 * (vcruntime140.dll beside an embedded one) and the system's. */
static int try_candidate(const Candidate *c, Notes *notes) {
    char why[512] = "";
    if (c->minor < OLDEST_MINOR) {
        note(notes, "  %s: %s is Python 3.%d; 3.%d or newer is needed\n", c->origin, u8(c->dll),
             c->minor, OLDEST_MINOR);
        return 0;
    }
    HMODULE handle = LoadLibraryExW(c->dll, NULL, LOAD_LIBRARY_SEARCH_DLL_LOAD_DIR |
                                                      LOAD_LIBRARY_SEARCH_DEFAULT_DIRS);
    if (!handle) {
        note(notes, "  %s: cannot load %s: %s\n", c->origin, u8(c->dll), last_error());
        return 0;
    }
    if (!resolve(handle, why, sizeof why)) {
        /* Nothing of it ran: unloaded, so that a later front end does not take it for a
         * Python the host loaded (use_present finds python3X.dll by name). */
        FreeLibrary(handle);
        note(notes, "  %s: %s: %s\n", c->origin, u8(c->dll), why);
        return 0;
    }
    if (!initialize(handle, c, why, sizeof why)) {
        note(notes, "  %s: %s: %s\n", c->origin, u8(c->dll), why);
        return 0;
    }
    return 1;
}

static char started_with[8192];
#define RUNTIME_NOTE "_pyfmu_runtime"

static const char *version(void) {
    static char text[32];
    snprintf(text, sizeof text, "%s", py.Py_GetVersion());
    text[strcspn(text, " ")] = '\0';
    return text;
}

/* Say which runtime was started, here and (as sys._pyfmu_runtime) to the other front ends. */
static void describe(const Candidate *c) {
    snprintf(started_with, sizeof started_with, "Python %s from %s (%.3000s, home %.3000s)",
             version(), c->origin, u8(c->dll), u8(c->home));
    PyGILState_STATE gil = py.PyGILState_Ensure();
    PyObject *text = py.PyUnicode_FromString(started_with);
    if (!text || py.PySys_SetObject(RUNTIME_NOTE, text) != 0) py.PyErr_Clear();
    if (text) py.Py_DecRef(text);
    py.PyGILState_Release(gil);
}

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

/* A python3X.dll already in the process: the host's (a Python host), another FMU's, or one the
 * host loaded that nobody started yet. */
static int use_present(Notes *notes) {
    HMODULE module = NULL;
    for (int minor = NEWEST_MINOR; minor >= OLDEST_MINOR && !module; --minor) {
        wchar_t name[32];
        _snwprintf(name, 32, L"python3%d.dll", minor);
        name[31] = 0;
        module = GetModuleHandleW(name);
    }
    if (!module) return 0;
    char why[512];
    if (!resolve(module, why, sizeof why)) {
        note(notes, "  this process: its Python runtime is unusable: %s\n", why);
        return -1;
    }
    if (py.Py_IsInitialized()) {
        describe_running();
        return 1;
    }
    wchar_t path[WPATH];
    Candidate c;
    DWORD n = GetModuleFileNameW(module, path, WPATH);
    if (n == 0 || n >= WPATH || !from_dll(&c, path, "preloaded in the host", notes)) return -1;
    if (!initialize(module, &c, why, sizeof why)) {
        note(notes, "  preloaded: %s\n", why);
        return -1;
    }
    describe(&c);
    return 1;
}

static int search_and_start(const char *resources_dir, Notes *notes) {
    Candidate c;
    wchar_t named[WPATH];
    DWORD n = GetEnvironmentVariableW(PYFMU_ENV, named, WPATH);
    if (n > 0 && n < WPATH) { /* the user's choice is final: no silent fallback */
        size_t len = wcslen(named);
        int ok = len > 4 && _wcsicmp(named + len - 4, L".dll") == 0
                     ? from_dll(&c, named, "PYFMU_PYTHON", notes)
                     : from_executable(&c, named, "PYFMU_PYTHON", notes);
        return ok && try_candidate(&c, notes) ? (describe(&c), 1) : 0;
    }
    if (from_embedded(&c, resources_dir, notes) && try_candidate(&c, notes)) return describe(&c), 1;
    if (from_registry(&c, notes) && try_candidate(&c, notes)) return describe(&c), 1;
    if (from_path(&c, notes) && try_candidate(&c, notes)) return describe(&c), 1;
    return 0;
}

/* Threads and the front ends of other FMUs in this process (each a DLL of its own, with its own
 * statics) must not start Python twice: a named mutex, unique to the process, makes them take
 * turns. After a failed start its handle stays open while this DLL is loaded, so that a later
 * front end cannot make a second one while a third still waits on this one. */
static HANDLE left_mutex;

__attribute__((destructor)) static void forget_lock(void) {
    if (left_mutex) CloseHandle(left_mutex);
}

static SRWLOCK lock = SRWLOCK_INIT;
static int outcome; /* 0 not tried, 1 ready, -1 failed */
static char failure[sizeof((Notes *)0)->text + 512];

static void start_once(const char *resources_dir) {
    wchar_t name[64];
    _snwprintf(name, 64, L"Local\\pyfmu-start-%lu", (unsigned long)GetCurrentProcessId());
    name[63] = 0;
    HANDLE mutex = CreateMutexW(NULL, FALSE, name);
    if (mutex) WaitForSingleObject(mutex, INFINITE);
    Notes notes = {.used = 0};
    notes.text[0] = '\0';
    int present = use_present(&notes);
    int ok = present == 1 || (present == 0 && search_and_start(resources_dir, &notes));
    if (mutex) {
        ReleaseMutex(mutex);
        if (ok) CloseHandle(mutex);
        else left_mutex = mutex;
    }
    outcome = ok ? 1 : -1;
    wchar_t named[8];
    DWORD set = GetEnvironmentVariableW(PYFMU_ENV, named, 8);
    if (!ok && set > 0)
        snprintf(failure, sizeof failure,
                 "the Python that PYFMU_PYTHON names is not usable:\n%sWhat to do: set "
                 "PYFMU_PYTHON to the python.exe or the python3X.dll of a 64-bit CPython 3.%d+ "
                 "that has its standard library, or unset it to let the FMU search.",
                 notes.text, OLDEST_MINOR);
    else if (!ok)
        snprintf(failure, sizeof failure,
                 "no usable Python runtime (a 64-bit CPython 3.%d or newer) was found. Tried, in "
                 "order:\n%sWhat to do: install a 64-bit CPython 3.%d+ from python.org, set "
                 "PYFMU_PYTHON to its python.exe or python3X.dll, or use an FMU built with "
                 "'cdpr-cosim build --embed-python'.",
                 OLDEST_MINOR, notes.text, OLDEST_MINOR);
}

int python_runtime_start(const char *resources_dir, const char **message) {
    AcquireSRWLockExclusive(&lock);
    if (outcome == 0) start_once(resources_dir);
    ReleaseSRWLockExclusive(&lock);
    *message = outcome == 1 ? started_with : failure;
    return outcome == 1;
}

#endif /* _WIN32 */
