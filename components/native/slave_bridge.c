/* Calls into a pythonfmu slave object (see slave_bridge.h). */
#include "slave_bridge.h"

#include <stdio.h>
#include <string.h>

#define GIL_TAKE PyGILState_STATE gil_ = py.PyGILState_Ensure()
#define GIL_GIVE py.PyGILState_Release(gil_)

static void emit(Slave *s, int status, const char *category, const char *message) {
    if (s->sink) s->sink(s->context, status, category, message);
}

static const char *utf8(PyObject *text) {
    const char *out = text ? py.PyUnicode_AsUTF8AndSize(text, NULL) : NULL;
    if (!out) py.PyErr_Clear();
    return out ? out : "?";
}

/* The pending exception as "what: Type: message", logged as an error and cleared. */
static void report_exception(Slave *s, const char *what) {
    PyObject *type = NULL, *value = NULL, *traceback = NULL;
    py.PyErr_Fetch(&type, &value, &traceback);
    PyObject *type_name = type ? py.PyObject_GetAttrString(type, "__name__") : NULL;
    if (!type_name) py.PyErr_Clear();
    PyObject *text = value ? py.PyObject_Str(value) : NULL;
    if (!text) py.PyErr_Clear();
    char message[4096];
    snprintf(message, sizeof message, "%s: %s raised %s: %s", s->instance_name, what,
             type_name ? utf8(type_name) : "an exception", text ? utf8(text) : "");
    emit(s, BRIDGE_ERROR, "logStatusError", message);
    PyObject *owned[] = {type, value, traceback, type_name, text};
    for (size_t i = 0; i < sizeof owned / sizeof *owned; ++i)
        if (owned[i]) py.Py_DecRef(owned[i]);
}

static long status_of(PyObject *message) {
    PyObject *status = py.PyObject_GetAttrString(message, "status");
    long value = status ? py.PyLong_AsLong(status) : BRIDGE_ERROR;
    if (value == -1 && py.PyErr_Occurred()) { /* a plain Enum: take its value */
        py.PyErr_Clear();
        PyObject *number = py.PyObject_GetAttrString(status, "value");
        value = number ? py.PyLong_AsLong(number) : BRIDGE_ERROR;
        if (number) py.Py_DecRef(number);
    }
    if (status) py.Py_DecRef(status);
    py.PyErr_Clear();
    return value;
}

/* Hand the messages the slave queued to the sink, then empty its queue. */
static void drain_log(Slave *s) {
    if (!s->log_queue) return;
    Py_ssize_t n = py.PyList_Size(s->log_queue);
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *message = py.PyList_GetItem(s->log_queue, i); /* borrowed */
        PyObject *text = py.PyObject_GetAttrString(message, "msg");
        PyObject *category = py.PyObject_GetAttrString(message, "category");
        if (!text || !category) py.PyErr_Clear();
        const char *category_text = category && category != py.None ? utf8(category) : "";
        emit(s, (int)status_of(message), category_text, utf8(text));
        if (text) py.Py_DecRef(text);
        if (category) py.Py_DecRef(category);
    }
    if (n > 0) py.PyList_SetSlice(s->log_queue, 0, n, NULL);
    py.PyErr_Clear();
}

/* Call object.method(*args) (args is stolen; NULL when it could not be made); a new reference
 * or NULL, reported. */
static PyObject *invoke(Slave *s, PyObject *object, const char *method, PyObject *args) {
    PyObject *callable = args ? py.PyObject_GetAttrString(object, method) : NULL;
    PyObject *result = callable ? py.PyObject_Call(callable, args, NULL) : NULL;
    if (callable) py.Py_DecRef(callable);
    if (args) py.Py_DecRef(args);
    drain_log(s);
    if (!result) report_exception(s, method);
    return result;
}

/* A tuple of the items (stolen), or NULL if any of them or the tuple could not be made. */
static PyObject *tuple_of(int n, PyObject *items[]) {
    PyObject *tuple = py.PyTuple_New(n);
    for (int i = 0; i < n; ++i)
        if (!items[i] && tuple) py.Py_DecRef(tuple), tuple = NULL;
    for (int i = 0; i < n; ++i) {
        if (tuple) py.PyTuple_SetItem(tuple, i, items[i]); /* steals */
        else if (items[i]) py.Py_DecRef(items[i]);
    }
    return tuple;
}

#define NO_ARGS tuple_of(0, NULL)

static int call_result(PyObject *result) {
    if (!result) return 0;
    py.Py_DecRef(result);
    return 1;
}

/* --- life cycle ----------------------------------------------------------------------------- */
/*
 * The FMU's package (resources/_<module>_<fingerprint>/, a name no other build has) is imported
 * from that folder alone, and nothing of it stays in the process's import state once its last
 * instance is freed (issue 27):
 *
 *  - No sys.path entry, not even for the duration of the import. Putting the resources folder on
 *    sys.path and taking it off afterwards would leave a window in which any import by another
 *    thread of the host (Python hosts run threads while an FMU instantiates: the import releases
 *    the GIL at every file read) searches the FMU's folder first, for every name; and a folder
 *    once on sys.path stays in sys.path_importer_cache. Instead a finder that answers for the
 *    package's own name only, and only from this FMU's folder, is first on sys.meta_path while
 *    the package is imported: the import machinery's own per-module locks then make concurrent
 *    instantiations of the same build wait for one import of it, and an import of any other
 *    name by another thread meanwhile never sees the FMU's folder. The package's submodules are
 *    found through its __path__, as for any package.
 *  - Instances of one build (here, or in another copy of this binary: each FMU unzipped has its
 *    own, with its own statics) share the package in sys.modules; their count is kept on the
 *    package module itself (PACKAGE_COUNT), changed only by C code that holds the GIL and runs no
 *    Python code between reading and writing it. When it drops to 0 and no instance is importing
 *    the package at that moment (one waiting on the import lock while another instance of the
 *    build was freed on its thread), the package and its submodules leave sys.modules, and the
 *    path-cache entries of its folders go too.
 */
#define PACKAGE_COUNT "_pyfmu_instances"

static const char HELPERS[] =
    "try:\n"
    "    from importlib.machinery import (BYTECODE_SUFFIXES, SOURCE_SUFFIXES, FileFinder,\n"
    "                                     SourceFileLoader, SourcelessFileLoader)\n"
    "except ImportError:  # a minimal embedded runtime: the same classes, frozen in\n"
    "    from _frozen_importlib_external import (BYTECODE_SUFFIXES, SOURCE_SUFFIXES, FileFinder,\n"
    "                                            SourceFileLoader, SourcelessFileLoader)\n"
    "import sys\n"
    "class OnePackageFinder:\n"
    "    'Finds the package ``name`` in ``folder``, and nothing else (for sys.meta_path).'\n"
    "    def __init__(self, name, folder):\n"
    "        self.name, self.folder = name, folder\n"
    "        self.pyfmu_package = name  # an import of it is under way (see pending_import)\n"
    "    def __repr__(self):\n"
    "        return f'<pyfmu finder of {self.name} in {self.folder}>'\n"
    "    def find_spec(self, fullname, path=None, target=None):\n"
    "        if fullname != self.name:\n"
    "            return None\n"
    "        finder = FileFinder(self.folder, (SourceFileLoader, SOURCE_SUFFIXES),\n"
    "                            (SourcelessFileLoader, BYTECODE_SUFFIXES))\n"
    "        return finder.find_spec(fullname, target)\n"
    "def forget_folders(package):\n"
    "    'Drop the path-cache entries of the package folders and of those below them.'\n"
    "    for folder in list(getattr(package, '__path__', ())):\n"
    "        for key in [k for k in list(sys.path_importer_cache) if isinstance(k, str)\n"
    "                    and (k == folder or k.startswith((folder + '/', folder + '\\\\')))]:\n"
    "            sys.path_importer_cache.pop(key, None)\n";

static PyObject *helpers; /* the namespace of HELPERS, made once per binary (under the GIL) */

static PyObject *helper(const char *name) {
    if (!helpers) {
        PyObject *builtins = py.PyImport_ImportModule("builtins");
        PyObject *exec = builtins ? py.PyObject_GetAttrString(builtins, "exec") : NULL;
        PyObject *namespace = py.PyDict_New();
        PyObject *items[] = {py.PyUnicode_FromString(HELPERS), namespace};
        if (namespace) py.Py_IncRef(namespace);
        PyObject *args = tuple_of(2, items);
        PyObject *done = exec && args ? py.PyObject_Call(exec, args, NULL) : NULL;
        if (done && !helpers) helpers = namespace, namespace = NULL; /* another thread may have */
        PyObject *owned[] = {builtins, exec, args, done, namespace};
        for (size_t i = 0; i < sizeof owned / sizeof *owned; ++i)
            if (owned[i]) py.Py_DecRef(owned[i]);
        if (!helpers) return NULL;
    }
    return py.PyDict_GetItemString(helpers, name); /* borrowed */
}

static long package_count(PyObject *package) {
    PyObject *count = py.PyObject_GetAttrString(package, PACKAGE_COUNT);
    long n = count ? py.PyLong_AsLong(count) : 0;
    if (count) py.Py_DecRef(count);
    py.PyErr_Clear();
    return n;
}

static void set_package_count(PyObject *package, long n) {
    PyObject *count = py.PyLong_FromLong(n);
    if (!count || py.PyObject_SetAttrString(package, PACKAGE_COUNT, count) != 0) py.PyErr_Clear();
    if (count) py.Py_DecRef(count);
}

/* Take the package ``top`` and its submodules out of sys.modules, and its folders out of the
 * path cache. The modules are held until all are out, so that no finalizer runs (and lets
 * another thread in) while sys.modules holds part of the package. */
static void purge_package(const char *top, PyObject *package) {
    PyObject *modules = py.PySys_GetObject("modules"); /* borrowed */
    PyObject *keys = modules ? py.PyDict_Keys(modules) : NULL;
    Py_ssize_t n = keys ? py.PyList_Size(keys) : 0;
    PyObject **held = n > 0 ? calloc((size_t)n, sizeof *held) : NULL;
    size_t top_length = strlen(top), n_held = 0;
    for (Py_ssize_t i = 0; held && i < n; ++i) {
        PyObject *key = py.PyList_GetItem(keys, i); /* borrowed */
        const char *name = key ? py.PyUnicode_AsUTF8AndSize(key, NULL) : NULL;
        if (!name) {
            py.PyErr_Clear();
            continue;
        }
        if (strncmp(name, top, top_length) != 0 || (name[top_length] && name[top_length] != '.'))
            continue;
        PyObject *module = py.PyDict_GetItemString(modules, name); /* borrowed */
        if (!module) continue;
        py.Py_IncRef(module);
        held[n_held++] = module;
        if (py.PyDict_DelItem(modules, key) != 0) py.PyErr_Clear();
    }
    PyObject *forget = package ? helper("forget_folders") : NULL;
    if (forget) {
        py.Py_IncRef(package);
        PyObject *items[] = {package};
        PyObject *args = tuple_of(1, items); /* holds the package: released below */
        PyObject *done = args ? py.PyObject_Call(forget, args, NULL) : NULL;
        if (done) py.Py_DecRef(done);
        if (args) py.Py_DecRef(args);
    }
    py.PyErr_Clear();
    for (size_t i = 0; i < n_held; ++i) py.Py_DecRef(held[i]);
    free(held);
    if (keys) py.Py_DecRef(keys);
}

/* Whether another instance is importing the package ``top`` now (its finder is on
 * sys.meta_path): that instance counts itself once its import is done, so the package stays. */
static int pending_import(const char *top) {
    int pending = 0;
    PyObject *meta_path = NULL;
    /* Scan the list sys.meta_path holds, again while another thread put a new one there during
     * a lookup (a lookup may run Python code): the last scan ends with sys.meta_path still the
     * list it read, and from there only C runs. The list is held while it is read. */
    do {
        if (meta_path) py.Py_DecRef(meta_path);
        meta_path = py.PySys_GetObject("meta_path"); /* borrowed, then held */
        if (!meta_path) break;
        py.Py_IncRef(meta_path);
        Py_ssize_t n = py.PyList_Size(meta_path);
        for (Py_ssize_t i = 0; !pending && i < n; ++i) {
            PyObject *finder = py.PyList_GetItem(meta_path, i); /* borrowed */
            if (finder) py.Py_IncRef(finder);
            PyObject *name = finder ? py.PyObject_GetAttrString(finder, "pyfmu_package") : NULL;
            const char *text = name ? py.PyUnicode_AsUTF8AndSize(name, NULL) : NULL;
            pending = text && strcmp(text, top) == 0;
            if (name) py.Py_DecRef(name);
            if (finder) py.Py_DecRef(finder);
            py.PyErr_Clear();
        }
    } while (!pending && py.PySys_GetObject("meta_path") != meta_path);
    if (meta_path) py.Py_DecRef(meta_path);
    return pending;
}

/* Take the package out of the import state if no instance uses or is importing it. The count is
 * read again after the last Python code (in pending_import): from there to the purge only C
 * runs, so no other thread can start to use the package in between. */
static void purge_if_unused(const char *top, PyObject *package) {
    if (package_count(package) > 0 || pending_import(top)) return;
    PyObject *modules = py.PySys_GetObject("modules");
    if (package_count(package) <= 0 && modules && py.PyDict_GetItemString(modules, top) == package)
        purge_package(top, package);
}

/* Put a new list in sys.meta_path: ``add`` first (unless NULL), then the current finders but
 * ``drop`` (by identity; NULL: none). The list is replaced, never changed in place: another
 * thread's import iterates the list it took from sys.meta_path when it started (importlib's
 * _find_spec binds it first), and an insertion or removal in that list, by this thread while
 * that import had released the GIL, would shift its elements under the iteration and make it
 * skip a finder (seen: the path finder skipped, a submodule of another FMU "not found").
 * Only C runs between reading sys.meta_path and setting the new list. Returns 0 on failure. */
static int replace_meta_path(PyObject *add, PyObject *drop) {
    PyObject *old = py.PySys_GetObject("meta_path"); /* borrowed */
    Py_ssize_t n = old ? py.PyList_Size(old) : -1;
    if (n < 0) {
        py.PyErr_Clear();
        return 0;
    }
    Py_ssize_t kept = 0;
    for (Py_ssize_t i = 0; i < n; ++i)
        if (py.PyList_GetItem(old, i) != drop) ++kept;
    PyObject *list = py.PyList_New(kept + (add != NULL));
    if (!list) return 0;
    Py_ssize_t k = 0;
    if (add) {
        py.Py_IncRef(add);
        py.PyList_SetItem(list, k++, add); /* steals the reference */
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *item = py.PyList_GetItem(old, i); /* borrowed */
        if (item == drop) continue;
        py.Py_IncRef(item);
        py.PyList_SetItem(list, k++, item);
    }
    int ok = py.PySys_SetObject("meta_path", list) == 0;
    py.Py_DecRef(list);
    return ok;
}

/* Import ``module`` of the package named by its first component, from s->resources alone, and
 * count this instance as a user of the package (s->package); a new reference, or NULL with the
 * exception pending. */
static PyObject *import_slave_module(Slave *s, const char *module) {
    snprintf(s->package_name, sizeof s->package_name, "%.*s", (int)strcspn(module, "."), module);
    PyObject *make = helper("OnePackageFinder");
    PyObject *items[] = {py.PyUnicode_FromString(s->package_name),
                         py.PyUnicode_FromString(s->resources)};
    PyObject *args = tuple_of(2, items);
    PyObject *finder = make && args ? py.PyObject_Call(make, args, NULL) : NULL;
    if (args) py.Py_DecRef(args);
    if (!finder || !replace_meta_path(finder, NULL)) {
        if (finder) py.Py_DecRef(finder);
        if (!py.PyErr_Occurred()) { /* say what failed: the caller reports no exception */
            char message[sizeof s->instance_name + 128];
            snprintf(message, sizeof message, "%s: could not put the FMU's finder on "
                     "sys.meta_path (is sys.meta_path a list?)", s->instance_name);
            emit(s, BRIDGE_ERROR, "logStatusError", message);
        }
        return NULL;
    }
    PyObject *imported = NULL, *package = NULL;
    /* A package that its last instance freed on another thread during this import's final
     * Python code has left sys.modules again: import it anew. */
    for (int attempt = 0; attempt < 3 && !package; ++attempt) {
        if (imported) py.Py_DecRef(imported);
        imported = py.PyImport_ImportModule(module);
        if (!imported) break;
        /* C only from the import's return to the count: no other thread runs in between. */
        PyObject *modules = py.PySys_GetObject("modules");
        package = modules ? py.PyDict_GetItemString(modules, s->package_name) : NULL;
    }
    replace_meta_path(NULL, finder);
    py.Py_DecRef(finder);
    if (package) {
        set_package_count(package, package_count(package) + 1);
        py.Py_IncRef(package);
        s->package = package;
        return imported;
    }
    if (imported) py.Py_DecRef(imported);
    /* Failed: what the import left of a package no instance uses goes (the error stays). */
    PyObject *type = NULL, *value = NULL, *traceback = NULL;
    py.PyErr_Fetch(&type, &value, &traceback);
    PyObject *modules = py.PySys_GetObject("modules");
    PyObject *left = modules ? py.PyDict_GetItemString(modules, s->package_name) : NULL;
    if (left) {
        py.Py_IncRef(left);
        purge_if_unused(s->package_name, left);
        py.Py_DecRef(left);
    }
    py.PyErr_Restore(type, value, traceback);
    return NULL;
}

/* This instance no longer uses its package: the last user takes it out of the import state. */
static void release_package(Slave *s) {
    PyObject *package = s->package;
    if (!package) return;
    s->package = NULL;
    set_package_count(package, package_count(package) - 1);
    purge_if_unused(s->package_name, package);
    py.Py_DecRef(package);
    py.PyErr_Clear();
}

static int instantiate(Slave *s) {
    PyObject *kwargs = py.PyDict_New(), *args = py.PyTuple_New(0);
    PyObject *name = py.PyUnicode_FromString(s->instance_name);
    PyObject *resources = py.PyUnicode_FromString(s->resources);
    PyObject *visible = py.PyBool_FromLong(s->visible);
    int ok = kwargs && args && name && resources && visible &&
             py.PyDict_SetItemString(kwargs, "instance_name", name) == 0 &&
             py.PyDict_SetItemString(kwargs, "resources", resources) == 0 &&
             py.PyDict_SetItemString(kwargs, "visible", visible) == 0;
    PyObject *object = ok ? py.PyObject_Call(s->cls, args, kwargs) : NULL;
    PyObject *owned[] = {kwargs, args, name, resources, visible};
    for (size_t i = 0; i < sizeof owned / sizeof *owned; ++i)
        if (owned[i]) py.Py_DecRef(owned[i]);
    if (!object) {
        report_exception(s, "creating the slave");
        return 0;
    }
    PyObject *queue = invoke(s, object, "_get_log_queue", NO_ARGS);
    if (!queue) {
        py.Py_DecRef(object);
        return 0;
    }
    if (s->object) py.Py_DecRef(s->object);
    if (s->log_queue) py.Py_DecRef(s->log_queue);
    s->object = object;
    s->log_queue = queue;
    drain_log(s);
    return 1;
}

int slave_create(Slave *s, const char *module, const char *cls) {
    GIL_TAKE;
    int ok = 0;
    PyObject *imported = NULL;
    if (!(imported = import_slave_module(s, module))) report_exception(s, "importing the slave module");
    else if (!(s->cls = py.PyObject_GetAttrString(imported, cls))) report_exception(s, "finding the slave class");
    else ok = instantiate(s);
    if (imported) py.Py_DecRef(imported);
    GIL_GIVE;
    return ok;
}

int slave_renew(Slave *s) {
    GIL_TAKE;
    int ok = instantiate(s);
    GIL_GIVE;
    return ok;
}

static void release_binding(Slave *s) {
    if (s->step) py.Py_DecRef(s->step);
    if (s->sync) py.Py_DecRef(s->sync);
    s->step = s->sync = NULL;
    for (int t = 0; t < 3; ++t) {
        for (size_t k = 0; s->vr_objects[t] && s->model && k < s->model->n_of_type[t]; ++k)
            if (s->vr_objects[t][k]) py.Py_DecRef(s->vr_objects[t][k]);
        free(s->vr_objects[t]);
        free(s->computed[t]);
        s->vr_objects[t] = NULL;
        s->computed[t] = NULL;
        s->n_computed[t] = 0;
    }
}

void slave_destroy(Slave *s) {
    GIL_TAKE;
    release_binding(s);
    PyObject *owned[] = {s->object, s->log_queue, s->strings, s->cls};
    for (size_t i = 0; i < sizeof owned / sizeof *owned; ++i)
        if (owned[i]) py.Py_DecRef(owned[i]);
    s->object = s->log_queue = s->strings = s->cls = NULL;
    release_package(s);
    GIL_GIVE;
}

int slave_call(Slave *s, const char *method) {
    GIL_TAKE;
    int ok = call_result(invoke(s, s->object, method, NO_ARGS));
    GIL_GIVE;
    return ok;
}

static PyObject *optional_float(int has, double value) {
    if (has) return py.PyFloat_FromDouble(value);
    py.Py_IncRef(py.None);
    return py.None;
}

int slave_setup_experiment(Slave *s, double start, int has_stop, double stop, int has_tolerance,
                           double tolerance) {
    GIL_TAKE;
    PyObject *items[] = {py.PyFloat_FromDouble(start), optional_float(has_stop, stop),
                         optional_float(has_tolerance, tolerance)};
    int ok = call_result(invoke(s, s->object, "setup_experiment", tuple_of(3, items)));
    GIL_GIVE;
    return ok;
}

/* --- Strings, call by call ------------------------------------------------------------------- */
static PyObject *references(const unsigned int vr[], size_t n) {
    PyObject *list = py.PyList_New((Py_ssize_t)n);
    for (size_t i = 0; list && i < n; ++i)
        py.PyList_SetItem(list, (Py_ssize_t)i, py.PyLong_FromUnsignedLong(vr[i]));
    return list;
}

int slave_get_strings(Slave *s, const unsigned int vr[], size_t n, const char *values[]) {
    GIL_TAKE;
    PyObject *items[] = {references(vr, n)};
    PyObject *result = invoke(s, s->object, "get_string", tuple_of(1, items));
    int ok = result && py.PySequence_Size(result) == (Py_ssize_t)n;
    for (size_t i = 0; ok && i < n; ++i) {
        PyObject *item = py.PySequence_GetItem(result, (Py_ssize_t)i);
        values[i] = item ? py.PyUnicode_AsUTF8AndSize(item, NULL) : NULL;
        ok = values[i] != NULL;
        if (item) py.Py_DecRef(item); /* the string lives on in the result, kept below */
    }
    if (result && !ok) report_exception(s, "get_string");
    if (ok) { /* the strings stay valid until the next fmi2GetString */
        if (s->strings) py.Py_DecRef(s->strings);
        s->strings = result;
    } else if (result) {
        py.Py_DecRef(result);
    }
    GIL_GIVE;
    return ok;
}

int slave_set_strings(Slave *s, const unsigned int vr[], size_t n, const char *const values[]) {
    GIL_TAKE;
    PyObject *list = py.PyList_New((Py_ssize_t)n);
    for (size_t i = 0; list && i < n; ++i)
        py.PyList_SetItem(list, (Py_ssize_t)i, py.PyUnicode_FromString(values[i]));
    PyObject *items[] = {references(vr, n), list};
    int ok = call_result(invoke(s, s->object, "set_string", tuple_of(2, items)));
    GIL_GIVE;
    return ok;
}

/* --- the exchange of values ------------------------------------------------------------------ */
/* A list of the value references of these slots of a type (new reference). */
static PyObject *vr_list(const Slave *s, int type, const size_t *slots, size_t n) {
    PyObject *list = py.PyList_New((Py_ssize_t)n);
    for (size_t k = 0; list && k < n; ++k) {
        PyObject *vr = s->vr_objects[type][slots ? slots[k] : k];
        py.Py_IncRef(vr);
        py.PyList_SetItem(list, (Py_ssize_t)k, vr);
    }
    return list;
}

static PyObject *box(int type, const Values *v, size_t slot) {
    switch (type) {
    case TYPE_REAL: return py.PyFloat_FromDouble(v->reals[slot]);
    case TYPE_INTEGER: return py.PyLong_FromLong(v->integers[slot]);
    default: return py.PyBool_FromLong(v->booleans[slot]);
    }
}

/* Store a value the slave returned; 0 if it is not of the type. */
static int unbox(int type, PyObject *item, Values *v, size_t slot) {
    switch (type) {
    case TYPE_REAL: v->reals[slot] = py.PyFloat_AsDouble(item); break;
    case TYPE_INTEGER: v->integers[slot] = (int)py.PyLong_AsLong(item); break;
    default: v->booleans[slot] = py.PyObject_IsTrue(item) == 1; break;
    }
    return py.PyErr_Occurred() == NULL;
}

static PyObject *none(void) {
    py.Py_IncRef(py.None);
    return py.None;
}

/* The dirty values as six arguments (Real, Integer, Boolean: references, values; None for a
 * type with none), into items[0..5]. */
static void dirty_arguments(const Slave *s, const Values *v, PyObject *items[6]) {
    for (int t = 0; t < 3; ++t) {
        size_t n = v->n_dirty[t];
        if (n == 0) {
            items[2 * t] = none();
            items[2 * t + 1] = none();
            continue;
        }
        items[2 * t] = vr_list(s, t, v->dirty[t], n);
        PyObject *values = py.PyList_New((Py_ssize_t)n);
        for (size_t k = 0; values && k < n; ++k)
            py.PyList_SetItem(values, (Py_ssize_t)k, box(t, v, v->dirty[t][k]));
        items[2 * t + 1] = values;
    }
}

/* Store lists[0..2] (Real, Integer, Boolean values of the given slots, or of all when slots is
 * NULL) into v; 0 (reported) if their lengths or types are not the bound ones. */
static int take_values(Slave *s, PyObject *result, Py_ssize_t first, Values *v, int all) {
    int ok = 1;
    for (int t = 0; ok && t < 3; ++t) {
        PyObject *list = py.PySequence_GetItem(result, first + t);
        size_t n = all ? s->model->n_of_type[t] : s->n_computed[t];
        ok = list && py.PySequence_Size(list) == (Py_ssize_t)n;
        for (size_t k = 0; ok && k < n; ++k) {
            PyObject *item = py.PySequence_GetItem(list, (Py_ssize_t)k);
            ok = item && unbox(t, item, v, all ? k : s->computed[t][k]);
            if (item) py.Py_DecRef(item);
        }
        if (list) py.Py_DecRef(list);
    }
    if (!ok && py.PyErr_Occurred()) report_exception(s, "taking the slave's values");
    else if (!ok) emit(s, BRIDGE_ERROR, "logStatusError", "the slave returned values that do not match the variables");
    return ok;
}

static int bind_lists(Slave *s, const Model *m) {
    for (int t = 0; t < 3; ++t) {
        s->vr_objects[t] = calloc(m->n_of_type[t] + 1, sizeof *s->vr_objects[t]);
        s->computed[t] = calloc(m->n_of_type[t] + 1, sizeof *s->computed[t]);
        if (!s->vr_objects[t] || !s->computed[t]) return 0;
    }
    for (size_t i = 0; i < m->n_vars; ++i) {
        const Variable *var = &m->vars[i];
        if (var->type == TYPE_STRING) continue;
        if (!(s->vr_objects[var->type][var->slot] = py.PyLong_FromUnsignedLong(var->vr))) return 0;
        if (model_computes(var)) s->computed[var->type][s->n_computed[var->type]++] = var->slot;
    }
    return 1;
}

int slave_bind(Slave *s, const Model *m) {
    GIL_TAKE;
    release_binding(s);
    s->model = m;
    int ok = bind_lists(s, m);
    PyObject *items[6];
    for (int t = 0; t < 3; ++t) {
        items[t] = ok ? vr_list(s, t, NULL, m->n_of_type[t]) : NULL;
        items[3 + t] = ok ? vr_list(s, t, s->computed[t], s->n_computed[t]) : NULL;
    }
    ok = call_result(invoke(s, s->object, "_fmi_bind", tuple_of(6, items)));
    if (ok) {
        s->step = py.PyObject_GetAttrString(s->object, "_fmi_step");
        s->sync = py.PyObject_GetAttrString(s->object, "_fmi_sync");
        ok = s->step && s->sync;
        if (!ok) report_exception(s, "binding the exchange");
    }
    GIL_GIVE;
    return ok;
}

static int pull(Slave *s, Values *v, const char *method, int all) {
    GIL_TAKE;
    PyObject *result = invoke(s, s->object, method, NO_ARGS);
    int ok = result && take_values(s, result, 0, v, all);
    if (result) py.Py_DecRef(result);
    GIL_GIVE;
    return ok;
}

int slave_pull_all(Slave *s, Values *v) { return pull(s, v, "_fmi_values", 1); }

int slave_pull_computed(Slave *s, Values *v) { return pull(s, v, "_fmi_computed", 0); }

/* Call a bound exchange method with leading arguments and the dirty values; the result is
 * (flag, Reals, Integers, Booleans). Returns the flag's truth, -1 if it raised. */
static int exchange(Slave *s, PyObject *method, int n_lead, PyObject *lead[], Values *v) {
    PyObject *items[8];
    for (int i = 0; i < n_lead; ++i) items[i] = lead[i];
    dirty_arguments(s, v, items + n_lead);
    PyObject *args = tuple_of(n_lead + 6, items);
    PyObject *result = args ? py.PyObject_Call(method, args, NULL) : NULL;
    if (args) py.Py_DecRef(args);
    drain_log(s);
    values_clear_dirty(v);
    if (!result) {
        report_exception(s, "the exchange with the slave");
        return -1;
    }
    PyObject *flag = py.PySequence_GetItem(result, 0);
    int answer = flag && py.PyObject_IsTrue(flag) == 1;
    if (flag) py.Py_DecRef(flag);
    if (!take_values(s, result, 1, v, 0)) answer = -1;
    py.Py_DecRef(result);
    return answer;
}

int slave_sync(Slave *s, Values *v) {
    GIL_TAKE;
    int answer = exchange(s, s->sync, 0, NULL, v);
    GIL_GIVE;
    return answer == 1;
}

int slave_step(Slave *s, Values *v, double t, double h, int *raised) {
    GIL_TAKE;
    PyObject *lead[] = {py.PyFloat_FromDouble(t), py.PyFloat_FromDouble(h)};
    int answer = exchange(s, s->step, 2, lead, v);
    GIL_GIVE;
    *raised = answer < 0;
    return answer == 1;
}

/* --- FMU states ---------------------------------------------------------------------------------- */
int slave_get_state(Slave *s, PyObject **state) {
    GIL_TAKE;
    *state = invoke(s, s->object, "_get_fmu_state", NO_ARGS);
    GIL_GIVE;
    return *state != NULL;
}

int slave_set_state(Slave *s, PyObject *state) {
    GIL_TAKE;
    py.Py_IncRef(state);
    PyObject *items[] = {state};
    /* the slave answers whether it restored the state (it logged why not) */
    PyObject *restored = invoke(s, s->object, "_set_fmu_state", tuple_of(1, items));
    int ok = restored && py.PyObject_IsTrue(restored) == 1;
    if (restored) py.Py_DecRef(restored);
    py.PyErr_Clear();
    GIL_GIVE;
    return ok;
}

void slave_free_state(PyObject *state) {
    if (!state) return;
    GIL_TAKE;
    py.Py_DecRef(state);
    GIL_GIVE;
}

int slave_serialize(Slave *s, PyObject *state, char *bytes, size_t *size) {
    GIL_TAKE;
    py.Py_IncRef(state);
    PyObject *items[] = {state};
    PyObject *result = invoke(s, s->cls, "_fmu_state_to_bytes", tuple_of(1, items));
    char *data = NULL;
    Py_ssize_t n = 0;
    int ok = result && py.PyBytes_AsStringAndSize(result, &data, &n) == 0;
    if (result && !ok) report_exception(s, "_fmu_state_to_bytes");
    if (ok && !bytes) *size = (size_t)n;
    else if (ok && (size_t)n == *size) memcpy(bytes, data, (size_t)n);
    else if (ok) ok = 0, emit(s, BRIDGE_ERROR, "logStatusError", "the serialized state changed size");
    if (result) py.Py_DecRef(result);
    GIL_GIVE;
    return ok;
}

int slave_deserialize(Slave *s, const char *bytes, size_t size, PyObject **state) {
    GIL_TAKE;
    /* the instance too: the decoder checks the bytes against its variables (logging why not) */
    py.Py_IncRef(s->object);
    PyObject *items[] = {py.PyBytes_FromStringAndSize(bytes, (Py_ssize_t)size), s->object};
    *state = invoke(s, s->cls, "_fmu_state_from_bytes", tuple_of(2, items));
    if (*state == py.None) { /* decoded at once: bytes the slave cannot decode are no state */
        py.Py_DecRef(*state);
        *state = NULL;
        char message[1200];
        snprintf(message, sizeof message, "%s: fmi2DeSerializeFMUstate refused: the bytes are "
                 "framed as a state of this FMU, but the slave cannot decode them as one of its "
                 "states", s->instance_name);
        emit(s, BRIDGE_ERROR, "logStatusError", message);
    }
    GIL_GIVE;
    return *state != NULL;
}
