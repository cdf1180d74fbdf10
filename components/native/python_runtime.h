/*
 * The Python runtime of an FMU whose model runs in Python: finding a CPython in the process or
 * on the machine, starting it once per process, and the part of its C API the front end uses.
 *
 * Compiled without Python.h: every function is looked up with dlsym in the runtime that is
 * found, so one binary works with any CPython 3.10 or newer (the functions below are in the
 * stable ABI, or unchanged since 3.8 in the case of the initialization calls).
 */
#ifndef PYFMU_PYTHON_RUNTIME_H
#define PYFMU_PYTHON_RUNTIME_H

#include <stddef.h>
#include <sys/types.h>
#include <wchar.h>

typedef struct _object PyObject;
typedef ssize_t Py_ssize_t;
typedef int PyGILState_STATE;
/* The layout of CPython's PyStatus, unchanged from 3.8 to 3.13. */
typedef struct {
    int type; /* 0 ok, 1 error, 2 exit */
    const char *func;
    const char *err_msg;
    int exitcode;
} PyStatus;

/* Return type, name, parameters of every C API function the front end calls. */
#define PYFMU_PY_FUNCTIONS(X)                                                                 \
    X(int, Py_IsInitialized, (void))                                                          \
    X(const char *, Py_GetVersion, (void))                                                    \
    X(void, Py_InitializeEx, (int))                                                           \
    X(void, Py_SetPythonHome, (const wchar_t *))                                              \
    X(void, Py_SetPath, (const wchar_t *))                                                    \
    X(wchar_t *, Py_DecodeLocale, (const char *, size_t *))                                   \
    X(void, PyPreConfig_InitIsolatedConfig, (void *))                                         \
    X(PyStatus, Py_PreInitialize, (const void *))                                             \
    X(void *, PyEval_SaveThread, (void))                                                      \
    X(PyGILState_STATE, PyGILState_Ensure, (void))                                            \
    X(void, PyGILState_Release, (PyGILState_STATE))                                           \
    X(PyObject *, PyImport_ImportModule, (const char *))                                      \
    X(PyObject *, PyObject_GetAttrString, (PyObject *, const char *))                         \
    X(PyObject *, PyObject_Call, (PyObject *, PyObject *, PyObject *))                        \
    X(PyObject *, PyObject_Str, (PyObject *))                                                 \
    X(int, PyObject_IsTrue, (PyObject *))                                                     \
    X(PyObject *, PyTuple_New, (Py_ssize_t))                                                  \
    X(int, PyTuple_SetItem, (PyObject *, Py_ssize_t, PyObject *))                             \
    X(PyObject *, PyList_New, (Py_ssize_t))                                                   \
    X(int, PyList_SetItem, (PyObject *, Py_ssize_t, PyObject *))                              \
    X(PyObject *, PyList_GetItem, (PyObject *, Py_ssize_t))                                   \
    X(Py_ssize_t, PyList_Size, (PyObject *))                                                  \
    X(int, PyList_Insert, (PyObject *, Py_ssize_t, PyObject *))                               \
    X(int, PyList_SetSlice, (PyObject *, Py_ssize_t, Py_ssize_t, PyObject *))                 \
    X(int, PySequence_Contains, (PyObject *, PyObject *))                                     \
    X(Py_ssize_t, PySequence_Size, (PyObject *))                                              \
    X(PyObject *, PySequence_GetItem, (PyObject *, Py_ssize_t))                               \
    X(PyObject *, PyDict_New, (void))                                                         \
    X(int, PyDict_SetItemString, (PyObject *, const char *, PyObject *))                      \
    X(PyObject *, PyDict_GetItemString, (PyObject *, const char *))                           \
    X(int, PyDict_DelItem, (PyObject *, PyObject *))                                          \
    X(PyObject *, PyDict_Keys, (PyObject *))                                                  \
    X(int, PyObject_SetAttrString, (PyObject *, const char *, PyObject *))                    \
    X(PyObject *, PyLong_FromLong, (long))                                                    \
    X(PyObject *, PyLong_FromUnsignedLong, (unsigned long))                                   \
    X(long, PyLong_AsLong, (PyObject *))                                                      \
    X(PyObject *, PyFloat_FromDouble, (double))                                               \
    X(double, PyFloat_AsDouble, (PyObject *))                                                 \
    X(PyObject *, PyBool_FromLong, (long))                                                    \
    X(PyObject *, PyUnicode_FromString, (const char *))                                       \
    X(const char *, PyUnicode_AsUTF8AndSize, (PyObject *, Py_ssize_t *))                      \
    X(PyObject *, PyBytes_FromStringAndSize, (const char *, Py_ssize_t))                      \
    X(int, PyBytes_AsStringAndSize, (PyObject *, char **, Py_ssize_t *))                      \
    X(PyObject *, PySys_GetObject, (const char *))                                            \
    X(int, PySys_SetObject, (const char *, PyObject *))                                       \
    X(PyObject *, PyErr_Occurred, (void))                                                     \
    X(void, PyErr_Fetch, (PyObject **, PyObject **, PyObject **))                             \
    X(void, PyErr_Restore, (PyObject *, PyObject *, PyObject *))                              \
    X(void, PyErr_Clear, (void))                                                              \
    X(void, Py_IncRef, (PyObject *))                                                          \
    X(void, Py_DecRef, (PyObject *))

typedef struct {
#define PYFMU_DECLARE(ret, name, params) ret(*name) params;
    PYFMU_PY_FUNCTIONS(PYFMU_DECLARE)
#undef PYFMU_DECLARE
    PyObject *None;
} PythonApi;

/* The runtime's functions, filled in by python_runtime_start (hidden in this binary). */
extern PythonApi py;

/*
 * Make a Python runtime ready in this process, once: the host's own when it has one, else the
 * first usable of (1) the Python named by the environment variable PYFMU_PYTHON (a python
 * executable or a libpython), (2) the Python embedded in the FMU (resources/python), (3) the
 * Python that built the FMU, (4) the python3 on PATH, (5) the libpython3.X that the dynamic
 * linker finds, newest first. The interpreter is started isolated (no site-packages, the host's
 * PYTHONPATH and PYTHONHOME ignored) and the GIL released. Threads and other front ends in the
 * process wait while one of them starts it.
 *
 * Returns 1 when ready; 0 with *message saying what was tried and what to do. On success
 * *message names the runtime in use (for a debug log).
 */
int python_runtime_start(const char *resources_dir, const char **message);

#endif
