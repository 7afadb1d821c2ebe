/*
 * pvishim: the linux64 binary a C host loads for a pythonfmu FMU (see docs/fmu-hosts.md).
 *
 * The FMU's binaries/linux64/<model>.so is this small library; the export layer that runs the
 * Python slave (our lean layer or pythonfmu's) sits beside it as <model>_python.so. This library
 * does not link libpython, so a host can always load it, and its fmi2Instantiate first makes
 * sure the embedded Python can start. Only then does it load the layer and hand every FMI call
 * through to it. A Python that cannot start would otherwise kill the host inside Py_Initialize
 * ("Fatal Python error: init_fs_encoding: ..."), with no FMI status returned.
 *
 * At the first fmi2Instantiate:
 *   1. if the process already runs an initialized Python (fmpy, libcosimpy, ...), it goes to 5;
 *   2. it loads libpython with RTLD_GLOBAL (the copy already loaded, else the soname through this
 *      library's RUNPATH, else the build interpreter's file): Python's C-extension modules (math,
 *      _struct, ...) look Python's symbols up in the global scope. If no libpython loads, it
 *      logs why and returns NULL;
 *   3. it picks the home explicitly: $PVI_PYTHONHOME if set, else the build interpreter's
 *      sys.base_prefix if this libpython is the build's file (with its executable as the program
 *      name, so that sys.executable is not whatever `python3` is first on the host's PATH). If that
 *      home lacks the standard library (lib/pythonX.Y/os.py, encodings/), it logs which Python,
 *      which home and what to install or set, and returns NULL;
 *   4. it initializes the interpreter itself, on a helper thread, from an *isolated* PyConfig: the
 *      host's PYTHONPATH, PYTHONHOME, PYTHONSTARTUP, ... and the user site are ignored (a broken
 *      `encodings` on the host's PYTHONPATH would otherwise abort it), no signal handlers are
 *      installed (the host owns SIGINT). Every PyStatus is checked: a failure (say a home whose
 *      standard library is broken) is logged with Python's own message and instantiate returns
 *      NULL; Py_Initialize, which turns such a failure into Py_FatalError, is never called. A failed
 *      initialization is not retried (a half-initialized runtime cannot be started again);
 *   5. it loads <model>_python.so (RTLD_LOCAL) and forwards fmi2Instantiate and all later calls;
 *      the layer finds Python initialized and leaves it as it is.
 * The checks of 2 and 3 are repeated for every instantiation until one succeeds; libpython stays
 * loaded for the life of the process (the interpreter is never finalized), the layer as long as this
 * library. Set PVI_SHIM_DEBUG=1 to have it report what it did on stderr.
 *
 * pvishim_config.h (written by pvi_cosim/shim.py) defines PVI_LIBPYTHON_SONAME,
 * PVI_LIBPYTHON_PATH, PVI_PYTHON_VERSION ("3.11"), PVI_PYTHON_HOME (narrow) and PVI_PYTHON_HOME_W
 * (wide) string literals, and PVI_PYTHON_EXECUTABLE_W (wide) if the build interpreter's executable
 * is known.
 */
/* Python.h for the PyConfig layout and the function types only: this library does not link libpython,
 * every Python function is looked up with dlsym once libpython is loaded. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <limits.h>
#include <link.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <wchar.h>

#include "fmi2FunctionTypes.h"
#include "pvishim_config.h"

#define EXPORT __attribute__((visibility("default")))

static void debug(const char *what, const char *detail) {
    const char *flag = getenv("PVI_SHIM_DEBUG");
    if (flag && *flag && *flag != '0') fprintf(stderr, "pvishim: %s%s%s\n", what, detail ? ": " : "", detail ? detail : "");
}

/* ---- the export layer's functions, forwarded ---- */

#define LAYER_FUNCTIONS(X)                                                                                 \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetDebugLogging) X(fmi2SetupExperiment)                   \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset)             \
    X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetReal) X(fmi2GetInteger)   \
    X(fmi2GetBoolean) X(fmi2GetString) X(fmi2DoStep) X(fmi2GetFMUstate) X(fmi2SetFMUstate)                 \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate)  \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives)        \
    X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus)                        \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

static struct {
#define MEMBER(name) name##TYPE *name;
    LAYER_FUNCTIONS(MEMBER)
#undef MEMBER
} layer;

static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
/* libpython is never closed: an initialized interpreter must outlive every FMU instance. The layer
 * goes when the host unloads this library (each FMU extracted anew would otherwise stay mapped). */
static void *libpython_handle, *layer_handle;

__attribute__((destructor)) static void unload_layer(void) {
    if (layer_handle) dlclose(layer_handle);
    layer_handle = NULL;
}

/* ---- step 2: libpython ---- */

/* Whether `handle` is the build interpreter's libpython file (not one found elsewhere). */
static int is_build_libpython(void *handle) {
    struct link_map *map = NULL;
    char loaded[PATH_MAX], built[PATH_MAX];
    if (dlinfo(handle, RTLD_DI_LINKMAP, &map) != 0 || !map || !map->l_name) return 0;
    if (!realpath(map->l_name, loaded) || !realpath(PVI_LIBPYTHON_PATH, built)) return 0;
    return strcmp(loaded, built) == 0;
}

static int python_running(void) {
    int (*is_initialized)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    return is_initialized && is_initialized();
}

static int load_libpython(char *why, size_t size) {
    if (libpython_handle) return 1;
    libpython_handle = dlopen(PVI_LIBPYTHON_SONAME, RTLD_NOW | RTLD_GLOBAL);
    if (!libpython_handle) {
        char first[512];
        snprintf(first, sizeof first, "%s", dlerror());
        libpython_handle = dlopen(PVI_LIBPYTHON_PATH, RTLD_NOW | RTLD_GLOBAL);
        if (!libpython_handle) {
            snprintf(why, size,
                     "cannot load the Python library it embeds: %s (and %s: %s). This FMU was built with Python "
                     PVI_PYTHON_VERSION " at " PVI_PYTHON_HOME "; install that Python (with its shared library "
                     PVI_LIBPYTHON_SONAME ") at the same path, or add the folder that holds " PVI_LIBPYTHON_SONAME
                     " to LD_LIBRARY_PATH, or use the native FMUs (docs/native.md)",
                     first, PVI_LIBPYTHON_PATH, dlerror());
            return 0;
        }
    }
    debug("libpython loaded with RTLD_GLOBAL", PVI_LIBPYTHON_SONAME);
    return 1;
}

/* ---- step 3: the home and its standard library ---- */

static int is_file(const char *path) {
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* The home Python will use goes to `home`, the program name to `*program` ("" and NULL when this
 * libpython is not the build's and PVI_PYTHONHOME is unset: Python then searches by itself). */
static void choose_home(char *home, size_t size, const char **source, const wchar_t **program) {
    const char *env = getenv("PVI_PYTHONHOME");
    home[0] = '\0';
    *program = NULL;
    if (env && *env) {
        snprintf(home, size, "%s", env);
        *source = "PVI_PYTHONHOME";
        return;
    }
    if (!is_build_libpython(libpython_handle)) {
        debug("libpython is not the build interpreter's; its home is not pinned", PVI_LIBPYTHON_PATH);
        *source = "none";
        return;
    }
#ifdef PVI_PYTHON_EXECUTABLE_W
    static const wchar_t executable[] = PVI_PYTHON_EXECUTABLE_W;
    *program = executable;
#endif
    snprintf(home, size, "%s", PVI_PYTHON_HOME);
    *source = "the build interpreter";
}

static int check_home(const char *home, const char *source, char *why, size_t size) {
    char path[PATH_MAX + 64];
    if (!home[0]) return 1;
    static const char *const needed[] = {"os.py", "encodings/__init__.py"};
    for (size_t k = 0; k < sizeof needed / sizeof *needed; k++) {
        snprintf(path, sizeof path, "%s/lib/python" PVI_PYTHON_VERSION "/%s", home, needed[k]);
        if (is_file(path)) continue;
        snprintf(why, size,
                 "the embedded Python " PVI_PYTHON_VERSION " (%s) cannot start: its home %s (from %s) has no standard "
                 "library (%s is missing). %s",
                 PVI_LIBPYTHON_SONAME, home, source, path,
                 strcmp(source, "PVI_PYTHONHOME") == 0
                     ? "Unset PVI_PYTHONHOME, or set it to the prefix of a Python " PVI_PYTHON_VERSION " installation "
                       "(this FMU was built with " PVI_PYTHON_HOME ")"
                     : "Reinstall Python " PVI_PYTHON_VERSION " at " PVI_PYTHON_HOME ", or set PVI_PYTHONHOME to the "
                       "prefix of a Python " PVI_PYTHON_VERSION " installation");
        return 0;
    }
    debug("standard library found under", home);
    return 1;
}

/* ---- step 4: an isolated interpreter ---- */

#define PY_FUNCTIONS(X)                                                                              \
    X(PyConfig_InitIsolatedConfig) X(PyConfig_SetBytesString) X(PyConfig_SetString) X(PyConfig_Clear) \
    X(Py_InitializeFromConfig) X(PyStatus_Exception) X(PyEval_SaveThread)

static struct {
#define PY_MEMBER(name) __typeof__(&name) name;
    PY_FUNCTIONS(PY_MEMBER)
#undef PY_MEMBER
} py;

typedef struct {
    const char *home, *source;
    const wchar_t *program;
    char *why;
    size_t size;
    int ok;
} InitJob;

static int status_ok(InitJob *job, PyStatus status, const char *step) {
    if (!py.PyStatus_Exception(status)) return 1;
    snprintf(job->why, job->size,
             "the embedded Python " PVI_PYTHON_VERSION " (%s) cannot start with home %s (from %s): %s failed%s%s%s%s",
             PVI_LIBPYTHON_SONAME, job->home[0] ? job->home : "(Python's own search)", job->source, step,
             status.func ? " in " : "", status.func ? status.func : "", status.err_msg ? ": " : "",
             status.err_msg ? status.err_msg : "");
    return 0;
}

/* Runs on a helper thread, as pythonfmu's and our layer's own start-up do: the thread that initializes
 * then releases the GIL, so any host thread can take it with PyGILState_Ensure. */
static void *initialize_isolated(void *arg) {
    InitJob *job = arg;
    PyConfig config;
    py.PyConfig_InitIsolatedConfig(&config);
    config.install_signal_handlers = 0;
    char program[PATH_MAX + 32];
    /* PVI_PYTHONHOME's own interpreter as sys.executable, not whatever python3 is first on PATH */
    snprintf(program, sizeof program, "%s/bin/python" PVI_PYTHON_VERSION, job->home);
    job->ok = (!job->home[0] || status_ok(job, py.PyConfig_SetBytesString(&config, &config.home, job->home), "setting the home")) &&
              (job->program ? status_ok(job, py.PyConfig_SetString(&config, &config.program_name, job->program),
                                        "setting the program name")
               : !job->home[0] || status_ok(job, py.PyConfig_SetBytesString(&config, &config.program_name, program),
                                            "setting the program name")) &&
              status_ok(job, py.Py_InitializeFromConfig(&config), "Py_InitializeFromConfig");
    py.PyConfig_Clear(&config);
    if (job->ok) py.PyEval_SaveThread();
    return NULL;
}

static char init_failure[2048]; /* set once an initialization has failed: it is not tried again */

static int start_python(char *why, size_t size) {
    if (init_failure[0]) {
        snprintf(why, size, "%s", init_failure);
        return 0;
    }
    char home[PATH_MAX];
    const char *source = "";
    const wchar_t *program = NULL;
    choose_home(home, sizeof home, &source, &program);
    if (!check_home(home, source, why, size)) return 0;
#define PY_RESOLVE(name)                                                                                     \
    if (!(py.name = (__typeof__(&name))dlsym(libpython_handle, #name))) {                                   \
        snprintf(why, size, "the Python library " PVI_LIBPYTHON_SONAME " has no %s (Python 3.8 or later needed)", #name); \
        return 0;                                                                                           \
    }
    PY_FUNCTIONS(PY_RESOLVE)
#undef PY_RESOLVE
    InitJob job = {home, source, program, why, size, 0};
    pthread_t thread;
    if (pthread_create(&thread, NULL, initialize_isolated, &job) != 0 || pthread_join(thread, NULL) != 0) {
        snprintf(why, size, "cannot start a thread to initialize the embedded Python");
        return 0;
    }
    if (!job.ok) {
        snprintf(init_failure, sizeof init_failure, "%s", why);
        return 0;
    }
    debug("isolated interpreter initialized with home", home[0] ? home : "(Python's own search)");
    return 1;
}

/* ---- step 5: the export layer ---- */

static int load_layer(char *why, size_t size) {
    Dl_info self;
    char path[PATH_MAX + 16];
    if (!dladdr((void *)&load_layer, &self) || !self.dli_fname) {
        snprintf(why, size, "cannot find its own file (dladdr failed)");
        return 0;
    }
    snprintf(path, sizeof path, "%s", self.dli_fname);
    char *dot = strrchr(path, '.');
    if (!dot || strcmp(dot, ".so") != 0) {
        snprintf(why, size, "its file %s does not end in .so", self.dli_fname);
        return 0;
    }
    snprintf(dot, sizeof path - (size_t)(dot - path), "_python.so");
    layer_handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!layer_handle) {
        snprintf(why, size, "cannot load its Python export layer: %s", dlerror());
        return 0;
    }
#define RESOLVE(name) layer.name = (name##TYPE *)dlsym(layer_handle, #name);
    LAYER_FUNCTIONS(RESOLVE)
#undef RESOLVE
    if (!layer.fmi2Instantiate) {
        snprintf(why, size, "its Python export layer %s has no fmi2Instantiate", path);
        return 0;
    }
    debug("export layer loaded", path);
    return 1;
}

/* All the steps, once they succeed; 1 if the layer is ready, else 0 with the reason in `why`. */
static int prepare(char *why, size_t size) {
    int ok = 1;
    pthread_mutex_lock(&load_lock);
    if (!layer_handle) {
        if (python_running()) debug("Python already initialized in this process; no checks", NULL);
        else ok = load_libpython(why, size) && start_python(why, size);
        ok = ok && load_layer(why, size);
    }
    pthread_mutex_unlock(&load_lock);
    return ok;
}

/* ---- the FMI 2.0 API ---- */

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resources, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn) {
    char why[2048];
    if (!prepare(why, sizeof why)) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              "%s: %s", instanceName ? instanceName : "FMU", why);
        else
            fprintf(stderr, "pvishim: %s\n", why);
        return NULL;
    }
    return layer.fmi2Instantiate(instanceName, fmuType, guid, resources, functions, visible, loggingOn);
}

EXPORT void fmi2FreeInstance(fmi2Component c) {
    if (layer.fmi2FreeInstance) layer.fmi2FreeInstance(c);
}

/* Each remaining function hands its arguments to the layer's; fmi2Error if the layer lacks it. */
#define FORWARD(name, params, args)                          \
    EXPORT fmi2Status name params {                          \
        return layer.name ? layer.name args : fmi2Error;     \
    }

typedef const fmi2ValueReference *VRs;
FORWARD(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]), (c, on, n, cats))
FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd, fmi2Real t1),
        (c, td, tol, t0, sd, t1))
FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (c))
FORWARD(fmi2Terminate, (fmi2Component c), (c))
FORWARD(fmi2Reset, (fmi2Component c), (c))
FORWARD(fmi2SetReal, (fmi2Component c, VRs vr, size_t n, const fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2SetInteger, (fmi2Component c, VRs vr, size_t n, const fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2SetBoolean, (fmi2Component c, VRs vr, size_t n, const fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2SetString, (fmi2Component c, VRs vr, size_t n, const fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2GetReal, (fmi2Component c, VRs vr, size_t n, fmi2Real v[]), (c, vr, n, v))
FORWARD(fmi2GetInteger, (fmi2Component c, VRs vr, size_t n, fmi2Integer v[]), (c, vr, n, v))
FORWARD(fmi2GetBoolean, (fmi2Component c, VRs vr, size_t n, fmi2Boolean v[]), (c, vr, n, v))
FORWARD(fmi2GetString, (fmi2Component c, VRs vr, size_t n, fmi2String v[]), (c, vr, n, v))
FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set), (c, t, h, no_set))
FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (c, s, n))
FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n))
FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s))
FORWARD(fmi2GetDirectionalDerivative,
        (fmi2Component c, VRs u, size_t nu, VRs z, size_t nz, const fmi2Real dv[], fmi2Real dz[]),
        (c, u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, VRs vr, size_t n, const fmi2Integer o[], const fmi2Real v[]),
        (c, vr, n, o, v))
FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, VRs vr, size_t n, const fmi2Integer o[], fmi2Real v[]),
        (c, vr, n, o, v))
FORWARD(fmi2CancelStep, (fmi2Component c), (c))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v))
FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v))
FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))
