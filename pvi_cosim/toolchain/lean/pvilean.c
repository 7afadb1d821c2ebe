/*
 * pvilean: a lean FMI 2.0 co-simulation export layer for pythonfmu slaves (see docs/fmu-hosts.md).
 *
 * It replaces pythonfmu 0.7's C++ binary (libpythonfmu-export.so renamed to <model>.so) in an FMU's
 * binaries/linux64 and drives the same Python slave (a pythonfmu.Fmi2Slave subclass, module named
 * in resources/slavemodule.txt) with the same statuses and log messages:
 *   - do_step() returning False is fmi2Discard; any Python exception is fmi2Fatal with the text
 *     "Fatal py exception encountered: [<where>] PyObject_CallMethod\n<repr(exception)>";
 *   - the slave's log queue goes to the host's logger callback (status, category; an empty
 *     category as NULL) when logging is on and the category is enabled (fmi2SetDebugLogging);
 *   - setup_experiment(start, stop|None, tolerance|None) runs at fmi2EnterInitializationMode;
 *   - FMU states are the slave's _get_fmu_state() objects, serialized by the class's
 *     _fmu_state_to_bytes/_fmu_state_from_bytes.
 * What it saves per call: the slave's methods are bound once at instantiation and called with
 * vectorcall; the value-reference list is reused while the host asks for the same batch and nobody
 * else holds it; the log queue is looked at only when it is not empty; no C++ std::function, no
 * format-string parsing, no attribute-name strings built per call.
 *
 * In a process without Python (a C host), the pvishim library in front has initialized the interpreter
 * (isolated, explicit home); without it the first fmi2Instantiate does so on a helper thread from an
 * isolated PyConfig and releases the GIL, as pythonfmu does; the interpreter is
 * never finalized (libpython is kept loaded by the pvishim library, which the FMU build also adds).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- FMI 2.0 types (the subset of fmi2FunctionTypes.h this layer uses) ---- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);
typedef struct {
    const fmi2CallbackLogger logger;
    const fmi2CallbackAllocateMemory allocateMemory;
    const fmi2CallbackFreeMemory freeMemory;
    const fmi2StepFinished stepFinished;
    const fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

#define EXPORT __attribute__((visibility("default")))

/* ---- one instance ---- */
enum { M_SET_REAL, M_GET_REAL, M_SET_INTEGER, M_GET_INTEGER, M_SET_BOOLEAN, M_GET_BOOLEAN, M_SET_STRING,
       M_GET_STRING, M_DO_STEP, M_SETUP, M_ENTER, M_EXIT, M_TERMINATE, M_GET_STATE, M_SET_STATE, N_METHODS };
static const char *const METHOD_NAMES[N_METHODS] = {
    "set_real", "get_real", "set_integer", "get_integer", "set_boolean", "get_boolean", "set_string",
    "get_string", "do_step", "setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
    "terminate", "_get_fmu_state", "_set_fmu_state"};

/* One batch of Real value references that the slave says are plain entries of Python objects'
 * __dict__ (FastReals._pvi_direct_plan): fmi2SetReal / fmi2GetReal of that batch move the doubles in
 * C, with no Python call. A batch is planned the second time in a row it comes (a master repeats its
 * batches every step; one-off batches cost a memcmp only). */
typedef struct {
    fmi2ValueReference *vr;
    size_t n, cap;
    int state; /* D_SEEN: met once; D_PLANNED: pairs valid; D_NONE: the slave has no plan for it */
    PyObject *pairs; /* tuple of (dict, name) */
    PyObject *alive; /* a list [True] the slave sets to [False] when its tables change */
} Direct;
enum { D_SEEN = 1, D_PLANNED = 2, D_NONE = 3 };
enum { D_GET = 0, D_SET = 1 };

typedef struct {
    char *name;
    char *resources;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int visible;
    int logging_on;
    size_t n_categories;
    char **categories;
    double start, stop, tolerance;
    int stop_defined, tolerance_defined;
    double last_successful_time;
    PyObject *cls, *slave, *log_queue;
    PyObject *methods[N_METHODS]; /* bound methods of the slave, or NULL where it has none */
    /* the value-reference list of the last call, reused while unchanged and held by nobody else */
    PyObject *vr_list;
    fmi2ValueReference *vr_cache;
    size_t vr_cap;
    PyObject *strings; /* bytes objects behind the char pointers fmi2GetString returned last */
    PyObject *plan_method; /* the slave's _pvi_direct_plan, or NULL */
    Direct direct[2];      /* [D_GET], [D_SET] */
} Instance;

/* ---- logging ---- */

static int category_enabled(const Instance *in, const char *category) {
    if (!in->logging_on) return 0;
    if (in->n_categories == 0) return 1;
    for (size_t i = 0; i < in->n_categories; i++)
        if (strcmp(in->categories[i], category) == 0) return 1;
    return 0;
}

static void emit(const Instance *in, fmi2Status status, const char *category, const char *message) {
    if (!in->logger || !category_enabled(in, category)) return;
    in->logger(in->env, in->name, status, *category ? category : NULL, "%s", message);
}

/* Forward what the slave queued (GIL held). Cheap when the queue is empty. */
static void drain_log(Instance *in) {
    PyObject *queue = in->log_queue;
    if (!queue || !PyList_Check(queue) || PyList_GET_SIZE(queue) == 0) return;
    PyObject *exc_type, *exc_value, *exc_tb;
    PyErr_Fetch(&exc_type, &exc_value, &exc_tb);
    Py_ssize_t n = PyList_GET_SIZE(queue);
    for (Py_ssize_t i = 0; i < n && i < PyList_GET_SIZE(queue); i++) {
        PyObject *msg = PyList_GET_ITEM(queue, i);
        Py_INCREF(msg);
        PyObject *text = PyObject_GetAttrString(msg, "msg");
        PyObject *category = PyObject_GetAttrString(msg, "category");
        PyObject *status = PyObject_GetAttrString(msg, "status");
        long code = status ? PyLong_AsLong(status) : (long)fmi2Error;
        const char *text_c = text && PyUnicode_Check(text) ? PyUnicode_AsUTF8(text) : NULL;
        const char *category_c = category && PyUnicode_Check(category) ? PyUnicode_AsUTF8(category) : "";
        PyErr_Clear();
        emit(in, (fmi2Status)code, category_c ? category_c : "", text_c ? text_c : "");
        Py_XDECREF(text);
        Py_XDECREF(category);
        Py_XDECREF(status);
        Py_DECREF(msg);
    }
    if (PyList_SetSlice(queue, 0, n, NULL) != 0) PyErr_Clear();
    PyErr_Restore(exc_type, exc_value, exc_tb);
}

/* Turn the pending Python exception into pythonfmu's fatal message (GIL held); returns fmi2Fatal. */
static fmi2Status fatal(Instance *in, const char *where) {
    PyObject *exc_type, *exc_value, *exc_tb;
    PyErr_Fetch(&exc_type, &exc_value, &exc_tb);
    PyErr_NormalizeException(&exc_type, &exc_value, &exc_tb);
    const char *detail = "unknown error";
    PyObject *repr = exc_value ? PyObject_Repr(exc_value) : NULL;
    if (repr) {
        const char *r = PyUnicode_AsUTF8(repr);
        if (r) detail = r;
    }
    PyErr_Clear();
    drain_log(in);
    size_t len = strlen(where) + strlen(detail) + 64;
    char *text = malloc(len);
    if (text) {
        snprintf(text, len, "Fatal py exception encountered: %s\n%s", where, detail);
        emit(in, fmi2Fatal, "", text);
        free(text);
    }
    Py_XDECREF(repr);
    Py_XDECREF(exc_type);
    Py_XDECREF(exc_value);
    Py_XDECREF(exc_tb);
    return fmi2Fatal;
}

/* ---- the interpreter ---- */

static pthread_mutex_t init_lock = PTHREAD_MUTEX_INITIALIZER;

/* Only reached without the pvishim library in front (which starts Python itself, with an explicit
 * home): an isolated PyConfig, so the host's PYTHON* variables cannot break the start-up, and the
 * PyStatus checked, so a failure is an FMI error and never Py_Initialize's Py_FatalError. */
static void *initialize_python(void *ok) {
    PyConfig config;
    PyConfig_InitIsolatedConfig(&config);
    config.install_signal_handlers = 0; /* the host owns SIGINT */
    PyStatus status = Py_InitializeFromConfig(&config);
    PyConfig_Clear(&config);
    *(int *)ok = !PyStatus_Exception(status);
    if (*(int *)ok) PyEval_SaveThread(); /* the GIL is free for the host's threads; this thread only did the set-up */
    return NULL;
}

/* Initialize Python unless the process already runs it; 0 on success. */
static int ensure_python(void) {
    int rc = 0;
    pthread_mutex_lock(&init_lock);
    if (!Py_IsInitialized()) {
        pthread_t thread;
        int ok = 0;
        if (pthread_create(&thread, NULL, initialize_python, &ok) != 0 || pthread_join(thread, NULL) != 0 || !ok) rc = -1;
        if (!Py_IsInitialized()) rc = -1;
    }
    pthread_mutex_unlock(&init_lock);
    return rc;
}

/* ---- instantiation ---- */

static char *copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *out = malloc(n);
    if (out) memcpy(out, s, n);
    return out;
}

/* pythonfmu's rule: "%20" -> " ", and a "file://" prefix removed. */
static char *resource_folder(const char *uri) {
    size_t n = strlen(uri);
    char *out = malloc(n + 1);
    if (!out) return NULL;
    size_t j = 0;
    for (size_t i = 0; i < n;) {
        if (strncmp(uri + i, "%20", 3) == 0) {
            out[j++] = ' ';
            i += 3;
        } else {
            out[j++] = uri[i++];
        }
    }
    out[j] = '\0';
    char *scheme = strstr(out, "file://");
    if (scheme) memmove(scheme, scheme + 7, strlen(scheme + 7) + 1);
    return out;
}

static char *first_line(const char *path) {
    FILE *f = fopen(path, "r");
    if (!f) return NULL;
    char buf[4096];
    char *line = fgets(buf, sizeof buf, f) ? buf : NULL;
    fclose(f);
    if (!line) return copy_string("");
    line[strcspn(line, "\r\n")] = '\0';
    return copy_string(line);
}

/* The module's class that derives from Fmi2Slave most deeply (pythonfmu's choice). New reference. */
static PyObject *find_slave_class(PyObject *module) {
    PyObject *dict = PyModule_GetDict(module);
    PyObject *key, *value, *best = NULL;
    Py_ssize_t pos = 0, best_depth = 0;
    while (PyDict_Next(dict, &pos, &key, &value)) {
        if (!PyType_Check(value)) continue;
        PyObject *mro = ((PyTypeObject *)value)->tp_mro;
        if (!mro || !PyTuple_Check(mro)) continue;
        for (Py_ssize_t i = 1; i < PyTuple_GET_SIZE(mro); i++) {
            PyTypeObject *base = (PyTypeObject *)PyTuple_GET_ITEM(mro, i);
            if (strcmp(base->tp_name, "Fmi2Slave") == 0 && i > best_depth) {
                best = value;
                best_depth = i;
            }
        }
    }
    Py_XINCREF(best);
    return best;
}

static void release_slave(Instance *in) {
    for (int d = 0; d < 2; d++) {
        Py_CLEAR(in->direct[d].pairs);
        Py_CLEAR(in->direct[d].alive);
        in->direct[d].state = 0;
        in->direct[d].n = 0;
    }
    Py_CLEAR(in->plan_method);
    for (int m = 0; m < N_METHODS; m++) Py_CLEAR(in->methods[m]);
    Py_CLEAR(in->log_queue);
    Py_CLEAR(in->slave);
    Py_CLEAR(in->vr_list);
    Py_CLEAR(in->strings);
}

/* Construct the slave object and bind its methods (GIL held); fmi2OK or fmi2Fatal. */
static fmi2Status construct(Instance *in) {
    release_slave(in);
    PyObject *args = PyTuple_New(0);
    PyObject *kwargs = Py_BuildValue("{ss,ss,sn,si}", "instance_name", in->name, "resources", in->resources,
                                     "logger", (Py_ssize_t)(void *)in, "visible", in->visible);
    in->slave = args && kwargs ? PyObject_Call(in->cls, args, kwargs) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kwargs);
    if (!in->slave) return fatal(in, "[initialize] PyObject_Call");
    in->log_queue = PyObject_CallMethod(in->slave, "_get_log_queue", NULL);
    if (!in->log_queue) PyErr_Clear();
    for (int m = 0; m < N_METHODS; m++) {
        in->methods[m] = PyObject_GetAttrString(in->slave, METHOD_NAMES[m]);
        if (!in->methods[m]) PyErr_Clear();
    }
    in->plan_method = PyObject_GetAttrString(in->slave, "_pvi_direct_plan");
    if (!in->plan_method) PyErr_Clear();
    return fmi2OK;
}

static void free_instance(Instance *in) {
    if (!in) return;
    free(in->name);
    free(in->resources);
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    free(in->vr_cache);
    free(in->direct[D_GET].vr);
    free(in->direct[D_SET].vr);
    free(in);
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                     fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)fmuType;
    (void)fmuGUID;
    Instance *in = calloc(1, sizeof *in);
    if (!in) return NULL;
    in->name = copy_string(instanceName ? instanceName : "");
    in->resources = resource_folder(fmuResourceLocation ? fmuResourceLocation : "");
    in->logger = functions ? functions->logger : NULL;
    in->env = functions ? functions->componentEnvironment : NULL;
    in->visible = visible ? 1 : 0;
    in->logging_on = loggingOn ? 1 : 0;
    in->last_successful_time = Py_NAN;
    if (!in->name || !in->resources) {
        free_instance(in);
        return NULL;
    }
    if (ensure_python() != 0) {
        emit(in, fmi2Fatal, "", "pvilean: could not initialize the Python interpreter");
        free_instance(in);
        return NULL;
    }
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status status = fmi2Fatal;
    size_t len = strlen(in->resources) + 32;
    char *path = malloc(len);
    char *module_name = NULL;
    PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
    PyObject *folder = PyUnicode_FromString(in->resources);
    if (!path || !sys_path || !folder || PyList_Insert(sys_path, 0, folder) != 0) {
        fatal(in, "[ctor] PyList_Insert");
        goto done;
    }
    snprintf(path, len, "%s/slavemodule.txt", in->resources);
    module_name = first_line(path);
    if (!module_name) {
        PyErr_Format(PyExc_FileNotFoundError, "cannot read %s", path);
        fatal(in, "[ctor] findClass");
        goto done;
    }
    PyObject *module = PyImport_ImportModule(module_name);
    if (!module) {
        fatal(in, "[ctor] findClass");
        goto done;
    }
    in->cls = find_slave_class(module);
    Py_DECREF(module);
    if (!in->cls) {
        PyErr_Format(PyExc_TypeError, "no class deriving from Fmi2Slave in module %s", module_name);
        fatal(in, "[ctor] findClass");
        goto done;
    }
    status = construct(in);
done:
    Py_XDECREF(folder);
    free(path);
    free(module_name);
    if (status != fmi2OK) {
        release_slave(in);
        Py_CLEAR(in->cls);
        PyGILState_Release(gil);
        free_instance(in);
        return NULL;
    }
    PyGILState_Release(gil);
    return in;
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    Instance *in = c;
    if (!in) return;
    PyGILState_STATE gil = PyGILState_Ensure();
    drain_log(in);
    release_slave(in);
    Py_CLEAR(in->cls);
    PyGILState_Release(gil);
    free_instance(in);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                      const fmi2String categories[]) {
    Instance *in = c;
    char **copies = nCategories ? calloc(nCategories, sizeof *copies) : NULL;
    if (nCategories && !copies) return fmi2Error;
    for (size_t i = 0; i < nCategories; i++) copies[i] = copy_string(categories[i] ? categories[i] : "");
    for (size_t i = 0; i < in->n_categories; i++) free(in->categories[i]);
    free(in->categories);
    in->categories = copies;
    in->n_categories = nCategories;
    in->logging_on = loggingOn ? 1 : 0;
    return fmi2OK;
}

/* ---- calling the slave ---- */

/* Call method m with nargs arguments (GIL held). New reference or NULL with an exception set. args
 * may be NULL for no arguments; otherwise args[-1] must be writable scratch (the bound method puts
 * the slave there instead of copying the arguments). */
static PyObject *call(Instance *in, int m, PyObject **args, size_t nargs) {
    PyObject *method = in->methods[m];
    if (!method) {
        PyErr_Format(PyExc_AttributeError, "the slave has no method %s", METHOD_NAMES[m]);
        return NULL;
    }
    if (nargs == 0) return PyObject_Vectorcall(method, NULL, 0, NULL);
    return PyObject_Vectorcall(method, args, nargs | PY_VECTORCALL_ARGUMENTS_OFFSET, NULL);
}

/* Call a method without arguments whose result is ignored. */
static fmi2Status call_void(Instance *in, int m, const char *where) {
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *r = call(in, m, NULL, 0);
    fmi2Status status = r ? fmi2OK : fatal(in, where);
    Py_XDECREF(r);
    if (status == fmi2OK) drain_log(in);
    PyGILState_Release(gil);
    return status;
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                      fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *in = c;
    in->start = startTime;
    in->stop = stopTime;
    in->stop_defined = stopTimeDefined ? 1 : 0;
    in->tolerance = tolerance;
    in->tolerance_defined = toleranceDefined ? 1 : 0;
    return fmi2OK;
}

EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *slots[4] = {NULL}, **args = slots + 1;
    args[0] = PyFloat_FromDouble(in->start);
    args[1] = in->stop_defined ? PyFloat_FromDouble(in->stop) : (Py_INCREF(Py_None), Py_None);
    args[2] = in->tolerance_defined ? PyFloat_FromDouble(in->tolerance) : (Py_INCREF(Py_None), Py_None);
    fmi2Status status = fmi2OK;
    PyObject *r = args[0] && args[1] && args[2] ? call(in, M_SETUP, args, 3) : NULL;
    for (int i = 0; i < 3; i++) Py_XDECREF(args[i]);
    if (!r) {
        status = fatal(in, "[setupExperiment] PyObject_CallMethod");
    } else {
        Py_DECREF(r);
        drain_log(in);
        r = call(in, M_ENTER, NULL, 0);
        if (!r) status = fatal(in, "[enterInitializationMode] PyObject_CallMethod");
        Py_XDECREF(r);
        if (status == fmi2OK) drain_log(in);
    }
    PyGILState_Release(gil);
    return status;
}

EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return call_void(c, M_EXIT, "[exitInitializationMode] PyObject_CallMethod");
}

EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return call_void(c, M_TERMINATE, "[terminate] PyObject_CallMethod"); }

EXPORT fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status status = construct(in);
    PyGILState_Release(gil);
    return status;
}

/* The value-reference list for this call (new reference): the previous one when the host passes the
 * same batch and no one else kept it, else a fresh list. */
static PyObject *vr_list(Instance *in, const fmi2ValueReference vr[], size_t nvr) {
    PyObject *list = in->vr_list;
    if (list && Py_REFCNT(list) == 1 && (size_t)PyList_GET_SIZE(list) == nvr &&
        (nvr == 0 || memcmp(in->vr_cache, vr, nvr * sizeof *vr) == 0)) {
        Py_INCREF(list);
        return list;
    }
    list = PyList_New((Py_ssize_t)nvr);
    if (!list) return NULL;
    for (size_t i = 0; i < nvr; i++) {
        PyObject *v = PyLong_FromUnsignedLong(vr[i]);
        if (!v) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, (Py_ssize_t)i, v);
    }
    if (nvr > in->vr_cap) {
        fmi2ValueReference *grown = realloc(in->vr_cache, nvr * sizeof *grown);
        if (!grown) return list; /* usable, just not cached */
        in->vr_cache = grown;
        in->vr_cap = nvr;
    }
    if (nvr) memcpy(in->vr_cache, vr, nvr * sizeof *vr);
    Py_XSETREF(in->vr_list, list);
    Py_INCREF(list);
    return list;
}

typedef enum { T_REAL, T_INTEGER, T_BOOLEAN, T_STRING } ValueType;

static PyObject *to_python(ValueType type, const void *values, size_t i) {
    switch (type) {
    case T_REAL: return PyFloat_FromDouble(((const fmi2Real *)values)[i]);
    case T_INTEGER: return PyLong_FromLong(((const fmi2Integer *)values)[i]);
    case T_BOOLEAN: return PyBool_FromLong(((const fmi2Boolean *)values)[i]);
    default: {
        const char *s = ((const fmi2String *)values)[i];
        return PyUnicode_FromString(s ? s : "");
    }
    }
}

/* Ask the slave for the batch's plan (GIL held); leaves D_PLANNED or D_NONE. */
static void direct_plan(Instance *in, int d, const fmi2ValueReference vr[], size_t nvr) {
    Direct *D = &in->direct[d];
    D->state = D_NONE;
    PyObject *vrs = vr_list(in, vr, nvr);
    PyObject *r = vrs ? PyObject_CallFunction(in->plan_method, "iO", d, vrs) : NULL;
    Py_XDECREF(vrs);
    if (!r) {
        PyErr_Clear();
        return;
    }
    if (PyTuple_Check(r) && PyTuple_GET_SIZE(r) == 2 && PyTuple_Check(PyTuple_GET_ITEM(r, 0)) &&
        (size_t)PyTuple_GET_SIZE(PyTuple_GET_ITEM(r, 0)) == nvr && PyList_Check(PyTuple_GET_ITEM(r, 1)) &&
        PyList_GET_SIZE(PyTuple_GET_ITEM(r, 1)) == 1) {
        PyObject *pairs = PyTuple_GET_ITEM(r, 0);
        int ok = 1;
        for (size_t i = 0; ok && i < nvr; i++) {
            PyObject *pair = PyTuple_GET_ITEM(pairs, (Py_ssize_t)i);
            ok = PyTuple_Check(pair) && PyTuple_GET_SIZE(pair) == 2 && PyDict_Check(PyTuple_GET_ITEM(pair, 0)) &&
                 PyUnicode_Check(PyTuple_GET_ITEM(pair, 1));
        }
        if (ok) {
            D->pairs = Py_NewRef(pairs);
            D->alive = Py_NewRef(PyTuple_GET_ITEM(r, 1));
            D->state = D_PLANNED;
        }
    }
    Py_DECREF(r);
}

/* Move a Real batch through its direct plan (GIL held): 1 done, 0 take the Python path. */
static int direct_try(Instance *in, int d, const fmi2ValueReference vr[], size_t nvr, void *values) {
    Direct *D = &in->direct[d];
    if (!in->plan_method || nvr == 0) return 0;
    if (!(D->n == nvr && D->state && memcmp(D->vr, vr, nvr * sizeof *vr) == 0)) {
        Py_CLEAR(D->pairs);
        Py_CLEAR(D->alive);
        if (nvr > D->cap) {
            fmi2ValueReference *grown = realloc(D->vr, nvr * sizeof *grown);
            if (!grown) {
                D->state = 0;
                return 0;
            }
            D->vr = grown;
            D->cap = nvr;
        }
        memcpy(D->vr, vr, nvr * sizeof *vr);
        D->n = nvr;
        D->state = D_SEEN;
        return 0;
    }
    if (D->state == D_PLANNED && PyList_GET_ITEM(D->alive, 0) != Py_True) {
        Py_CLEAR(D->pairs);
        Py_CLEAR(D->alive);
        D->state = D_SEEN; /* the slave's tables changed: plan again */
    }
    if (D->state == D_SEEN) direct_plan(in, d, vr, nvr);
    if (D->state != D_PLANNED) return 0;
    PyObject *pairs = D->pairs;
    if (d == D_SET) {
        const fmi2Real *v = values;
        for (size_t i = 0; i < nvr; i++) {
            PyObject *pair = PyTuple_GET_ITEM(pairs, (Py_ssize_t)i);
            PyObject *f = PyFloat_FromDouble(v[i]);
            if (!f || PyDict_SetItem(PyTuple_GET_ITEM(pair, 0), PyTuple_GET_ITEM(pair, 1), f) < 0) {
                Py_XDECREF(f);
                PyErr_Clear();
                D->state = D_NONE;
                return 0;
            }
            Py_DECREF(f);
        }
        return 1;
    }
    fmi2Real *out = values;
    for (size_t i = 0; i < nvr; i++) {
        PyObject *pair = PyTuple_GET_ITEM(pairs, (Py_ssize_t)i);
        PyObject *item = PyDict_GetItemWithError(PyTuple_GET_ITEM(pair, 0), PyTuple_GET_ITEM(pair, 1));
        if (item && PyFloat_CheckExact(item)) {
            out[i] = PyFloat_AS_DOUBLE(item);
            continue;
        }
        double x = item ? PyFloat_AsDouble(item) : -1.0;
        if (!item || (x == -1.0 && PyErr_Occurred())) {
            /* gone or not a number: the slave's own get_real says what is wrong */
            PyErr_Clear();
            Py_CLEAR(D->pairs);
            Py_CLEAR(D->alive);
            D->state = D_SEEN;
            return 0;
        }
        out[i] = x;
    }
    return 1;
}

static fmi2Status set_values(Instance *in, int m, const char *where, ValueType type, const fmi2ValueReference vr[],
                             size_t nvr, const void *values) {
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status status = fmi2OK;
    if (type == T_REAL && direct_try(in, D_SET, vr, nvr, (void *)values)) {
        PyGILState_Release(gil);
        return fmi2OK;
    }
    PyObject *slots[3] = {NULL, vr_list(in, vr, nvr), PyList_New((Py_ssize_t)nvr)}, **args = slots + 1;
    int ok = args[0] && args[1];
    for (size_t i = 0; ok && i < nvr; i++) {
        PyObject *v = to_python(type, values, i);
        if (!v) ok = 0;
        else PyList_SET_ITEM(args[1], (Py_ssize_t)i, v);
    }
    PyObject *r = ok ? call(in, m, args, 2) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    if (!r) status = fatal(in, where);
    else {
        Py_DECREF(r);
        drain_log(in);
    }
    PyGILState_Release(gil);
    return status;
}

static fmi2Status get_values(Instance *in, int m, const char *where, ValueType type, const fmi2ValueReference vr[],
                             size_t nvr, void *values) {
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status status = fmi2OK;
    if (type == T_REAL && direct_try(in, D_GET, vr, nvr, values)) {
        PyGILState_Release(gil);
        return fmi2OK;
    }
    PyObject *slots[2] = {NULL, vr_list(in, vr, nvr)};
    PyObject *r = slots[1] ? call(in, m, slots + 1, 1) : NULL;
    Py_XDECREF(slots[1]);
    PyObject *seq = r ? PySequence_Fast(r, "get_* must return a list") : NULL;
    Py_XDECREF(r);
    if (seq && (size_t)PySequence_Fast_GET_SIZE(seq) < nvr) {
        PyErr_Format(PyExc_IndexError, "%s returned %zd values for %zu value references", METHOD_NAMES[m],
                     PySequence_Fast_GET_SIZE(seq), nvr);
        Py_CLEAR(seq);
    }
    if (type == T_STRING && seq) {
        Py_CLEAR(in->strings);
        in->strings = PyList_New((Py_ssize_t)nvr);
        if (!in->strings) Py_CLEAR(seq);
    }
    PyObject **items = seq ? PySequence_Fast_ITEMS(seq) : NULL;
    for (size_t i = 0; items && i < nvr; i++) {
        PyObject *item = items[i];
        switch (type) {
        case T_REAL: ((fmi2Real *)values)[i] = PyFloat_AsDouble(item); break;
        case T_INTEGER: ((fmi2Integer *)values)[i] = (fmi2Integer)PyLong_AsLong(item); break;
        case T_BOOLEAN: {
            int t = PyObject_IsTrue(item);
            ((fmi2Boolean *)values)[i] = t > 0;
            break;
        }
        default: {
            PyObject *b = PyUnicode_AsEncodedString(item, "utf-8", NULL);
            if (b) {
                PyList_SET_ITEM(in->strings, (Py_ssize_t)i, b);
                ((fmi2String *)values)[i] = PyBytes_AS_STRING(b);
            } else {
                Py_INCREF(Py_None);
                PyList_SET_ITEM(in->strings, (Py_ssize_t)i, Py_None);
                ((fmi2String *)values)[i] = "";
            }
        }
        }
    }
    Py_XDECREF(seq);
    if (!seq || PyErr_Occurred()) status = fatal(in, where);
    else drain_log(in);
    PyGILState_Release(gil);
    return status;
}

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    return set_values(c, M_SET_REAL, "[setReal] PyObject_CallMethod", T_REAL, vr, nvr, value);
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Integer value[]) {
    return set_values(c, M_SET_INTEGER, "[setInteger] PyObject_CallMethod", T_INTEGER, vr, nvr, value);
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                 const fmi2Boolean value[]) {
    return set_values(c, M_SET_BOOLEAN, "[setBoolean] PyObject_CallMethod", T_BOOLEAN, vr, nvr, value);
}
EXPORT fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    return set_values(c, M_SET_STRING, "[setString] PyObject_CallMethod", T_STRING, vr, nvr, value);
}
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values(c, M_GET_REAL, "[getReal] PyObject_CallMethod", T_REAL, vr, nvr, value);
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    return get_values(c, M_GET_INTEGER, "[getInteger] PyObject_CallMethod", T_INTEGER, vr, nvr, value);
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    return get_values(c, M_GET_BOOLEAN, "[getBoolean] PyObject_CallMethod", T_BOOLEAN, vr, nvr, value);
}
EXPORT fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    return get_values(c, M_GET_STRING, "[getString] PyObject_CallMethod", T_STRING, vr, nvr, value);
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                             fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *slots[3] = {NULL, PyFloat_FromDouble(currentCommunicationPoint),
                          PyFloat_FromDouble(communicationStepSize)};
    PyObject **args = slots + 1;
    PyObject *r = args[0] && args[1] ? call(in, M_DO_STEP, args, 2) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    fmi2Status status;
    int ok = r ? PyObject_IsTrue(r) : -1;
    Py_XDECREF(r);
    if (ok < 0) {
        status = fatal(in, "[doStep] PyObject_CallMethod");
    } else {
        drain_log(in);
        if (ok) {
            in->last_successful_time = currentCommunicationPoint + communicationStepSize;
            status = fmi2OK;
        } else {
            in->last_successful_time = currentCommunicationPoint;
            status = fmi2Discard;
        }
    }
    PyGILState_Release(gil);
    return status;
}

/* ---- FMU state ---- */

EXPORT fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *r = call(in, M_GET_STATE, NULL, 0);
    fmi2Status status = fmi2OK;
    if (!r) status = fatal(in, "[_get_fmu_state] PyObject_CallMethod");
    else {
        *state = r; /* owned by the host until fmi2FreeFMUstate */
        drain_log(in);
    }
    PyGILState_Release(gil);
    return status;
}

EXPORT fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *slots[2] = {NULL, state ? (PyObject *)state : Py_None};
    PyObject *r = call(in, M_SET_STATE, slots + 1, 1);
    fmi2Status status = fmi2OK;
    if (!r) status = fatal(in, "[_set_fmu_state] PyObject_CallMethod");
    else {
        Py_DECREF(r);
        drain_log(in);
    }
    PyGILState_Release(gil);
    return status;
}

EXPORT fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    (void)c;
    if (!state || !*state) return fmi2OK;
    PyGILState_STATE gil = PyGILState_Ensure();
    Py_DECREF((PyObject *)*state);
    *state = NULL;
    PyGILState_Release(gil);
    return fmi2OK;
}

/* The class's _fmu_state_to_bytes(state) as a new bytes reference, or NULL with an exception set. */
static PyObject *state_bytes(Instance *in, fmi2FMUstate state) {
    PyObject *arg = state ? (PyObject *)state : Py_None;
    PyObject *r = PyObject_CallMethod(in->cls, "_fmu_state_to_bytes", "(O)", arg);
    if (r && !PyBytes_Check(r)) {
        Py_DECREF(r);
        PyErr_SetString(PyExc_TypeError, "_fmu_state_to_bytes must return bytes");
        return NULL;
    }
    return r;
}

EXPORT fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *b = state_bytes(in, state);
    fmi2Status status = fmi2OK;
    if (!b) status = fatal(in, "[SerializedFMUstateSize] PyObject_CallMethod");
    else {
        *size = (size_t)PyBytes_GET_SIZE(b);
        Py_DECREF(b);
        drain_log(in);
    }
    PyGILState_Release(gil);
    return status;
}

EXPORT fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serializedState[],
                                        size_t size) {
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *b = state_bytes(in, state);
    fmi2Status status = fmi2OK;
    if (b && (size_t)PyBytes_GET_SIZE(b) > size) {
        PyErr_Format(PyExc_ValueError, "the serialized state has %zd bytes, the buffer %zu", PyBytes_GET_SIZE(b),
                     size);
        Py_CLEAR(b);
    }
    if (!b) status = fatal(in, "[SerializeFMUstate] PyObject_CallMethod");
    else {
        memcpy(serializedState, PyBytes_AS_STRING(b), (size_t)PyBytes_GET_SIZE(b));
        Py_DECREF(b);
        drain_log(in);
    }
    PyGILState_Release(gil);
    return status;
}

EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                          fmi2FMUstate *state) {
    Instance *in = c;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *b = PyBytes_FromStringAndSize(serializedState, (Py_ssize_t)size);
    PyObject *r = b ? PyObject_CallMethod(in->cls, "_fmu_state_from_bytes", "(O)", b) : NULL;
    Py_XDECREF(b);
    fmi2Status status = fmi2OK;
    if (!r) status = fatal(in, "[DeSerializeFMUstate] PyObject_CallMethod");
    else {
        *state = r; /* as pythonfmu: a state passed in is not reused */
        drain_log(in);
    }
    PyGILState_Release(gil);
    return status;
}

/* ---- what pythonfmu does not support either ---- */

static fmi2Status unsupported(fmi2Component c, const char *category, const char *what) {
    Instance *in = c;
    if (in) emit(in, fmi2Error, category, what);
    return fmi2Error;
}

EXPORT fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na,
                                               const fmi2ValueReference b[], size_t nb, const fmi2Real d[],
                                               fmi2Real e[]) {
    (void)a, (void)na, (void)b, (void)nb, (void)d, (void)e;
    return unsupported(c, "cppfmu", "FMI function not supported: fmi2GetDirectionalDerivative");
}
EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "cppfmu", "FMI function not supported: fmi2SetRealInputDerivatives");
}
EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "cppfmu", "FMI function not supported: fmiGetRealOutputDerivatives");
}
EXPORT fmi2Status fmi2CancelStep(fmi2Component c) {
    return unsupported(c, "", "FMI function not supported: fmi2CancelStep");
}
EXPORT fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return unsupported(c, "", "FMI function not supported: fmi2GetStatus");
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *in = c;
    if (s == fmi2LastSuccessfulTime) {
        *value = in->last_successful_time;
        return fmi2OK;
    }
    return unsupported(c, "", "Invalid status inquiry for fmi2GetRealStatus");
}
EXPORT fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return unsupported(c, "", "Invalid status inquiry for fmi2GetIntegerStatus");
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    return unsupported(c, "", "Invalid status inquiry for fmi2GetBooleanStatus");
}
EXPORT fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return unsupported(c, "", "Invalid status inquiry for fmi2GetStringStatus");
}
