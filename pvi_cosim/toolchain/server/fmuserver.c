/* pvi-cosim's FMU server: one FMU instance in a process of its own (docs/fmu-hosts.md, "Isolation").
 *
 * The master starts this program with two pipes as its standard input and output, and talks to it in
 * frames: a request is {u32 op = OP_BATCH, u32 length} and a batch of sub-requests {u32 op, u32 length,
 * payload}; the server runs them in order, stops at the first FMI status worse than warning, and
 * answers with one REPLY frame {i32 sub-requests run, i32 worst status, the outputs of those run}.
 * Log messages of the FMU are written at once as LOG frames {i32 status, category NUL, message NUL},
 * so that the lines logged just before a crash are already in the pipe when the process dies.
 *
 * The same source builds for Linux (gcc, dlopen) and Windows (mingw-w64, LoadLibrary; run under wine
 * on Linux). It includes no FMI header: the few C types of FMI 2.0 and 3.0 it calls through are
 * written out below. Standard output is moved away from the channel before the FMU is loaded, so an
 * FMU that prints cannot corrupt it (its output goes to standard error, which the master keeps).
 */
#define __USE_MINGW_ANSI_STDIO 1
#ifndef _WIN32
#define _GNU_SOURCE
#endif
#include <signal.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef _WIN32
#include <fcntl.h>
#include <io.h>
#include <windows.h>
#define READ _read
#define WRITE _write
#else
#include <dlfcn.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <unistd.h>
#define READ read
#define WRITE write
#endif

enum { OP_BATCH = 100, OP_LOAD = 1, OP_INSTANTIATE, OP_DEBUG_LOGGING, OP_SETUP_EXPERIMENT, OP_ENTER_INIT,
       OP_EXIT_INIT, OP_SET, OP_GET, OP_DO_STEP, OP_GET_STATE, OP_SET_STATE, OP_FREE_STATE, OP_TERMINATE,
       OP_FREE, OP_QUIT, OP_BOOLEAN_STATUS };
enum { FRAME_REPLY = 1, FRAME_LOG = 2, FRAME_DIED = 3 };
enum { ST_OK = 0, ST_WARNING = 1, ST_ERROR = 3 };
/* How the process is ending, in a DIED frame {u32 how, u32 code, i32 sub-request running or -1}. */
enum { DIED_SIGNAL = 1, DIED_EXIT = 2, DIED_EXCEPTION = 3 };

/* Value types on the wire: FMI 2.0 Real, Integer, Boolean, String; FMI 3.0 Float64 ... Binary. */
enum { T2_REAL = 0, T2_INTEGER, T2_BOOLEAN, T2_STRING,
       T3_FLOAT64 = 10, T3_FLOAT32, T3_INT8, T3_UINT8, T3_INT16, T3_UINT16, T3_INT32, T3_UINT32,
       T3_INT64, T3_UINT64, T3_BOOLEAN, T3_STRING, T3_BINARY, T_COUNT };
static const char *TYPE_NAME[T_COUNT] = {
    [T2_REAL] = "Real", [T2_INTEGER] = "Integer", [T2_BOOLEAN] = "Boolean", [T2_STRING] = "String",
    [T3_FLOAT64] = "Float64", [T3_FLOAT32] = "Float32", [T3_INT8] = "Int8", [T3_UINT8] = "UInt8",
    [T3_INT16] = "Int16", [T3_UINT16] = "UInt16", [T3_INT32] = "Int32", [T3_UINT32] = "UInt32",
    [T3_INT64] = "Int64", [T3_UINT64] = "UInt64", [T3_BOOLEAN] = "Boolean", [T3_STRING] = "String",
    [T3_BINARY] = "Binary"};
static const size_t TYPE_SIZE[T_COUNT] = {
    [T2_REAL] = 8, [T2_INTEGER] = 4, [T2_BOOLEAN] = 4, [T3_FLOAT64] = 8, [T3_FLOAT32] = 4, [T3_INT8] = 1,
    [T3_UINT8] = 1, [T3_INT16] = 2, [T3_UINT16] = 2, [T3_INT32] = 4, [T3_UINT32] = 4, [T3_INT64] = 8,
    [T3_UINT64] = 8, [T3_BOOLEAN] = 1};

/* The FMI C types this server needs (FMI 2.0 and 3.0 standards, section "Header files"). */
typedef void (*Logger2)(void *env, const char *instance, int status, const char *category, const char *message, ...);
typedef struct {
    Logger2 logger;
    void *(*allocate)(size_t n, size_t size);
    void (*release)(void *p);
    void (*step_finished)(void *env, int status);
    void *env;
} Callbacks2;
typedef void (*Logger3)(void *env, int status, const char *category, const char *message);
typedef int (*Status0)(void *c);
typedef int (*Values)(void *c, const uint32_t *vr, size_t n, void *values);
typedef int (*Values3)(void *c, const uint32_t *vr, size_t n, void *values, size_t n_values);
typedef int (*Binary3)(void *c, const uint32_t *vr, size_t n, size_t *sizes, void *values, size_t n_values);

typedef struct {
    int version; /* 2 or 3 */
    void *lib;
    void *c;
    void *(*instantiate2)(const char *, int, const char *, const char *, const Callbacks2 *, int, int);
    void *(*instantiate3)(const char *, const char *, const char *, bool, bool, bool, bool, const uint32_t *,
                          size_t, void *, Logger3, void *);
    int (*debug2)(void *, int, size_t, const char *const *);
    int (*debug3)(void *, bool, size_t, const char *const *);
    int (*setup2)(void *, int, double, double, int, double);
    int (*enter2)(void *);
    int (*enter3)(void *, bool, double, double, bool, double);
    Status0 exit_init, terminate;
    void (*free_instance)(void *);
    int (*step2)(void *, double, double, int);
    int (*step3)(void *, double, double, bool, bool *, bool *, bool *, double *);
    int (*get_state)(void *, void **);
    int (*set_state)(void *, void *);
    int (*free_state)(void *, void **);
    int (*boolean_status2)(void *, int, int *);
    void *set[T_COUNT];
    void *get[T_COUNT];
} Fmu;

static Fmu fmu;
static int chan_in = 0, chan_out = 1;
static void *states[4096]; /* FMU states by handle (index + 1) */
static char instance_name[256] = "fmu";
/* the sub-request of the batch being run (-1 between batches): a DIED frame names it */
static volatile int32_t running = -1;

static void put_all(const void *data, size_t n) {
    const char *p = data;
    while (n > 0) {
        int w = (int)WRITE(chan_out, p, (unsigned)n);
        if (w <= 0) exit(70); /* the master is gone */
        p += w;
        n -= (size_t)w;
    }
}

static int get_all(void *data, size_t n) {
    char *p = data;
    while (n > 0) {
        int r = (int)READ(chan_in, p, (unsigned)n);
        if (r <= 0) return -1;
        p += r;
        n -= (size_t)r;
    }
    return 0;
}

static void frame(uint32_t kind, const void *a, size_t na, const void *b, size_t nb) {
    char stackbuf[4096];
    size_t total = 8 + na + nb;
    char *buf = total <= sizeof stackbuf ? stackbuf : malloc(total);
    uint32_t head[2] = {kind, (uint32_t)(na + nb)};
    if (!buf) exit(71);
    memcpy(buf, head, 8);
    if (na) memcpy(buf + 8, a, na);
    if (nb) memcpy(buf + 8 + na, b, nb);
    put_all(buf, total); /* one write: a log frame is whole in the pipe or not at all */
    if (buf != stackbuf) free(buf);
}

static void log_frame(int status, const char *category, const char *message) {
    size_t nc = strlen(category ? category : "") + 1, nm = strlen(message ? message : "") + 1;
    char *body = malloc(4 + nc + nm);
    int32_t st = status;
    if (!body) return;
    memcpy(body, &st, 4);
    memcpy(body + 4, category ? category : "", nc);
    memcpy(body + 4 + nc, message ? message : "", nm);
    frame(FRAME_LOG, body, 4 + nc + nm, NULL, 0);
    free(body);
}

static void server_log(const char *fmt, ...) {
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    log_frame(ST_ERROR, "pvi-server", msg);
}

static void logger2(void *env, const char *instance, int status, const char *category, const char *fmt, ...) {
    char stackbuf[2048], *msg = stackbuf;
    va_list ap;
    int n;
    (void)env; (void)instance;
    va_start(ap, fmt);
    n = vsnprintf(stackbuf, sizeof stackbuf, fmt ? fmt : "", ap);
    va_end(ap);
    if (n >= (int)sizeof stackbuf && (msg = malloc((size_t)n + 1)) != NULL) {
        va_start(ap, fmt);
        vsnprintf(msg, (size_t)n + 1, fmt, ap);
        va_end(ap);
    }
    log_frame(status, category, msg ? msg : stackbuf);
    if (msg && msg != stackbuf) free(msg);
}

static void logger3(void *env, int status, const char *category, const char *message) {
    (void)env;
    log_frame(status, category, message);
}

/* -- loading ------------------------------------------------------------------------------------ */

static void *symbol(const char *name) {
#ifdef _WIN32
    return (void *)GetProcAddress((HMODULE)fmu.lib, name);
#else
    return dlsym(fmu.lib, name);
#endif
}

static int load(int version, const char *path) {
    static const char *access2[] = {"Real", "Integer", "Boolean", "String"};
    char name[64];
    int t;
    fmu.version = version;
#ifdef _WIN32
    {
        char dir[MAX_PATH];
        char *slash;
        strncpy(dir, path, sizeof dir - 1);
        dir[sizeof dir - 1] = 0;
        slash = strrchr(dir, '\\');
        if (slash) *slash = 0;
        SetDllDirectoryA(dir); /* DLLs the FMU ships beside its own are found */
        fmu.lib = (void *)LoadLibraryA(path);
        if (!fmu.lib) {
            server_log("cannot load %s (LoadLibrary error %lu)", path, (unsigned long)GetLastError());
            return ST_ERROR;
        }
    }
#else
    fmu.lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!fmu.lib) {
        server_log("cannot load %s: %s", path, dlerror());
        return ST_ERROR;
    }
#endif
    if (version == 2) {
        *(void **)&fmu.instantiate2 = symbol("fmi2Instantiate");
        *(void **)&fmu.debug2 = symbol("fmi2SetDebugLogging");
        *(void **)&fmu.setup2 = symbol("fmi2SetupExperiment");
        *(void **)&fmu.enter2 = symbol("fmi2EnterInitializationMode");
        *(void **)&fmu.exit_init = symbol("fmi2ExitInitializationMode");
        *(void **)&fmu.terminate = symbol("fmi2Terminate");
        *(void **)&fmu.free_instance = symbol("fmi2FreeInstance");
        *(void **)&fmu.step2 = symbol("fmi2DoStep");
        *(void **)&fmu.get_state = symbol("fmi2GetFMUstate");
        *(void **)&fmu.set_state = symbol("fmi2SetFMUstate");
        *(void **)&fmu.free_state = symbol("fmi2FreeFMUstate");
        *(void **)&fmu.boolean_status2 = symbol("fmi2GetBooleanStatus");
        for (t = 0; t < 4; t++) {
            snprintf(name, sizeof name, "fmi2Set%s", access2[t]);
            fmu.set[t] = symbol(name);
            snprintf(name, sizeof name, "fmi2Get%s", access2[t]);
            fmu.get[t] = symbol(name);
        }
        if (!fmu.instantiate2 || !fmu.step2) {
            server_log("%s exports no fmi2Instantiate/fmi2DoStep: not an FMI 2.0 co-simulation binary", path);
            return ST_ERROR;
        }
    } else {
        *(void **)&fmu.instantiate3 = symbol("fmi3InstantiateCoSimulation");
        *(void **)&fmu.debug3 = symbol("fmi3SetDebugLogging");
        *(void **)&fmu.enter3 = symbol("fmi3EnterInitializationMode");
        *(void **)&fmu.exit_init = symbol("fmi3ExitInitializationMode");
        *(void **)&fmu.terminate = symbol("fmi3Terminate");
        *(void **)&fmu.free_instance = symbol("fmi3FreeInstance");
        *(void **)&fmu.step3 = symbol("fmi3DoStep");
        *(void **)&fmu.get_state = symbol("fmi3GetFMUState");
        *(void **)&fmu.set_state = symbol("fmi3SetFMUState");
        *(void **)&fmu.free_state = symbol("fmi3FreeFMUState");
        for (t = T3_FLOAT64; t <= T3_BINARY; t++) {
            snprintf(name, sizeof name, "fmi3Set%s", TYPE_NAME[t]);
            fmu.set[t] = symbol(name);
            snprintf(name, sizeof name, "fmi3Get%s", TYPE_NAME[t]);
            fmu.get[t] = symbol(name);
        }
        if (!fmu.instantiate3 || !fmu.step3) {
            server_log("%s exports no fmi3InstantiateCoSimulation/fmi3DoStep: not an FMI 3.0 co-simulation "
                       "binary", path);
            return ST_ERROR;
        }
    }
    return ST_OK;
}

/* -- the output of a batch ---------------------------------------------------------------------- */

static char *out_buf;
static size_t out_len, out_cap;

static void reserve(size_t n) {
    if (out_len + n > out_cap) {
        size_t cap = out_cap ? out_cap : 4096;
        while (cap < out_len + n) cap *= 2;
        out_buf = realloc(out_buf, cap);
        if (!out_buf) exit(71);
        out_cap = cap;
    }
}

static void emit(const void *data, size_t n) {
    reserve(n);
    memcpy(out_buf + out_len, data, n);
    out_len += n;
}

/* -- one sub-request ---------------------------------------------------------------------------- */

typedef struct {
    const char *p, *end;
    int bad;
} Reader;

static const void *take(Reader *r, size_t n) {
    const char *p = r->p;
    if ((size_t)(r->end - r->p) < n) {
        r->bad = 1;
        return NULL;
    }
    r->p += n;
    return p;
}

static uint32_t take_u32(Reader *r) {
    const void *p = take(r, 4);
    uint32_t v = 0;
    if (p) memcpy(&v, p, 4);
    return v;
}

static double take_f64(Reader *r) {
    const void *p = take(r, 8);
    double v = 0;
    if (p) memcpy(&v, p, 8);
    return v;
}

static const char *take_str(Reader *r) {
    const char *s = r->p;
    while (r->p < r->end && *r->p) r->p++;
    if (r->p >= r->end) {
        r->bad = 1;
        return "";
    }
    r->p++;
    return s;
}

static int missing(const char *what) {
    server_log("the FMU does not provide %s", what);
    return ST_ERROR;
}

/* SET and GET: {u32 type, u32 nvr, u32 nvalues, u32 vr[nvr], values}; nvalues > nvr for FMI 3.0 arrays. */
static int do_set(Reader *r) {
    uint32_t type = take_u32(r), n = take_u32(r), nv = take_u32(r), i;
    const uint32_t *vr;
    void *fn;
    if (type >= T_COUNT || !TYPE_NAME[type]) return missing("this value type");
    vr = take(r, 4 * (size_t)n);
    fn = fmu.set[type];
    if (r->bad) return ST_ERROR;
    if (!fn) return missing(TYPE_NAME[type]);
    if (type == T2_STRING || type == T3_STRING || type == T3_BINARY) {
        const char **values = calloc(nv ? nv : 1, sizeof *values);
        size_t *sizes = calloc(nv ? nv : 1, sizeof *sizes);
        int st;
        for (i = 0; i < nv; i++) {
            sizes[i] = take_u32(r);
            values[i] = take(r, sizes[i]);
        }
        if (r->bad) st = ST_ERROR;
        else if (type == T3_BINARY) st = ((Binary3)fn)(fmu.c, vr, n, sizes, (void *)values, nv);
        else {
            /* strings arrive with their NUL */
            st = fmu.version == 2 ? ((Values)fn)(fmu.c, vr, n, (void *)values)
                                  : ((Values3)fn)(fmu.c, vr, n, (void *)values, nv);
        }
        free(values);
        free(sizes);
        return st;
    }
    {
        const void *values = take(r, TYPE_SIZE[type] * nv);
        if (r->bad) return ST_ERROR;
        return fmu.version == 2 ? ((Values)fn)(fmu.c, vr, n, (void *)values)
                                : ((Values3)fn)(fmu.c, vr, n, (void *)values, nv);
    }
}

static int do_get(Reader *r) {
    uint32_t type = take_u32(r), n = take_u32(r), nv = take_u32(r), i;
    const uint32_t *vr;
    void *fn;
    int st;
    if (type >= T_COUNT || !TYPE_NAME[type]) return missing("this value type");
    vr = take(r, 4 * (size_t)n);
    fn = fmu.get[type];
    if (r->bad) return ST_ERROR;
    if (!fn) return missing(TYPE_NAME[type]);
    if (type == T2_STRING || type == T3_STRING || type == T3_BINARY) {
        const char **values = calloc(nv ? nv : 1, sizeof *values);
        size_t *sizes = calloc(nv ? nv : 1, sizeof *sizes);
        if (type == T3_BINARY) st = ((Binary3)fn)(fmu.c, vr, n, sizes, (void *)values, nv);
        else st = fmu.version == 2 ? ((Values)fn)(fmu.c, vr, n, (void *)values)
                                   : ((Values3)fn)(fmu.c, vr, n, (void *)values, nv);
        if (st <= ST_WARNING) {
            for (i = 0; i < nv; i++) {
                uint32_t len = type == T3_BINARY ? (uint32_t)sizes[i] : (values[i] ? (uint32_t)strlen(values[i]) : 0);
                emit(&len, 4);
                if (len) emit(values[i], len);
            }
        }
        free(values);
        free(sizes);
        return st;
    }
    {
        size_t bytes = TYPE_SIZE[type] * nv;
        reserve(bytes);
        st = fmu.version == 2 ? ((Values)fn)(fmu.c, vr, n, out_buf + out_len)
                              : ((Values3)fn)(fmu.c, vr, n, out_buf + out_len, nv);
        if (st <= ST_WARNING) out_len += bytes;
        return st;
    }
}

/* An FMU that embeds CPython (pythonfmu) takes the GIL with PyGILState_Ensure in every FMI call. In
 * a thread that has no Python thread state of its own, each such call creates one and destroys it
 * again, which made a pythonfmu plant's step cost ~350 us here instead of ~10 us. This server calls
 * the FMU from its main thread only: it takes a thread state (and the GIL) once and keeps it, and the
 * FMU's own Ensure/Release then only count. */
static void keep_python_thread_state(void) {
#ifndef _WIN32
    static int kept = 0;
    void *ensure;
    if (kept) return;
    ensure = dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    if (ensure && dlsym(RTLD_DEFAULT, "Py_IsInitialized") && ((int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized"))()) {
        ((int (*)(void))ensure)();
        kept = 1;
    }
#endif
}

static int do_instantiate(Reader *r) {
    static Callbacks2 cb;
    uint32_t logging_on = take_u32(r);
    const char *name = take_str(r), *token = take_str(r), *resources = take_str(r);
    if (r->bad) return ST_ERROR;
    strncpy(instance_name, name, sizeof instance_name - 1);
    if (fmu.version == 2) {
        cb.logger = logger2;
        cb.allocate = calloc;
        cb.release = free;
        cb.step_finished = NULL;
        cb.env = NULL;
        fmu.c = fmu.instantiate2(name, 1 /* fmi2CoSimulation */, token, resources, &cb, 0, (int)logging_on);
    } else {
        /* no event mode, no early return (as the in-process unit: docs/master.md) */
        fmu.c = fmu.instantiate3(name, token, resources, false, logging_on != 0, false, false, NULL, 0, NULL,
                                 logger3, NULL);
    }
    if (!fmu.c) {
        server_log("fmi%dInstantiate%s returned NULL", fmu.version, fmu.version == 3 ? "CoSimulation" : "");
        return ST_ERROR;
    }
    keep_python_thread_state();
    return ST_OK;
}

static int do_debug_logging(Reader *r) {
    uint32_t on = take_u32(r), n = take_u32(r), i;
    const char **cats = calloc(n ? n : 1, sizeof *cats);
    int st;
    for (i = 0; i < n; i++) cats[i] = take_str(r);
    if (r->bad) st = ST_ERROR;
    else if (fmu.version == 2) st = fmu.debug2 ? fmu.debug2(fmu.c, (int)on, n, cats) : missing("fmi2SetDebugLogging");
    else st = fmu.debug3 ? fmu.debug3(fmu.c, on != 0, n, cats) : missing("fmi3SetDebugLogging");
    free(cats);
    return st;
}

static int do_step(Reader *r) {
    double t = take_f64(r), h = take_f64(r);
    uint32_t no_prior = take_u32(r);
    if (r->bad) return ST_ERROR;
    if (fmu.version == 2) return fmu.step2(fmu.c, t, h, (int)no_prior);
    {
        bool event = false, terminate = false, early = false;
        double last = t + h;
        int st = fmu.step3(fmu.c, t, h, no_prior != 0, &event, &terminate, &early, &last);
        uint32_t flags = (event ? 1u : 0u) | (terminate ? 2u : 0u) | (early ? 4u : 0u);
        emit(&flags, 4);
        emit(&last, 8);
        return st;
    }
}

static int do_state(uint32_t op, Reader *r) {
    uint64_t handle = 0; /* GET_STATE answers one; SET_STATE and FREE_STATE name one */
    int st;
    if (op != OP_GET_STATE) {
        const void *p = take(r, 8);
        if (r->bad) return ST_ERROR;
        memcpy(&handle, p, 8);
    }
    if (op == OP_GET_STATE) {
        size_t i;
        if (!fmu.get_state) return missing("get FMU state");
        for (i = 0; i < sizeof states / sizeof *states && states[i]; i++) {}
        if (i == sizeof states / sizeof *states) {
            server_log("too many FMU states held at once");
            return ST_ERROR;
        }
        st = fmu.get_state(fmu.c, &states[i]);
        handle = i + 1;
        emit(&handle, 8);
        return st;
    }
    if (handle == 0 || handle > sizeof states / sizeof *states || !states[handle - 1]) {
        server_log("no FMU state with handle %lu", (unsigned long)handle);
        return ST_ERROR;
    }
    if (op == OP_SET_STATE) return fmu.set_state ? fmu.set_state(fmu.c, states[handle - 1]) : missing("set FMU state");
    st = fmu.free_state ? fmu.free_state(fmu.c, &states[handle - 1]) : missing("free FMU state");
    states[handle - 1] = NULL;
    return st;
}

static int run_one(uint32_t op, Reader *r, int *quit) {
    switch (op) {
    case OP_LOAD: {
        uint32_t version = take_u32(r);
        const char *path = take_str(r);
        return r->bad ? ST_ERROR : load((int)version, path);
    }
    case OP_INSTANTIATE: return do_instantiate(r);
    case OP_DEBUG_LOGGING: return do_debug_logging(r);
    case OP_SETUP_EXPERIMENT:
    case OP_ENTER_INIT: {
        uint32_t tol_def = take_u32(r), stop_def = take_u32(r);
        double tol = take_f64(r), start = take_f64(r), stop = take_f64(r);
        if (r->bad) return ST_ERROR;
        if (fmu.version == 3) {
            if (op == OP_SETUP_EXPERIMENT) return ST_OK;
            return fmu.enter3(fmu.c, tol_def != 0, tol, start, stop_def != 0, stop);
        }
        if (op == OP_SETUP_EXPERIMENT) return fmu.setup2 ? fmu.setup2(fmu.c, (int)tol_def, tol, start, (int)stop_def, stop)
                                                       : missing("fmi2SetupExperiment");
        return fmu.enter2 ? fmu.enter2(fmu.c) : missing("fmi2EnterInitializationMode");
    }
    case OP_EXIT_INIT: return fmu.exit_init ? fmu.exit_init(fmu.c) : missing("ExitInitializationMode");
    case OP_SET: return do_set(r);
    case OP_GET: return do_get(r);
    case OP_DO_STEP: return do_step(r);
    case OP_GET_STATE:
    case OP_SET_STATE:
    case OP_FREE_STATE: return do_state(op, r);
    case OP_TERMINATE: return fmu.terminate ? fmu.terminate(fmu.c) : missing("Terminate");
    case OP_FREE:
        if (fmu.free_instance && fmu.c) fmu.free_instance(fmu.c);
        fmu.c = NULL;
        return ST_OK;
    case OP_QUIT: *quit = 1; return ST_OK;
    case OP_BOOLEAN_STATUS: { /* fmi2GetBooleanStatus(kind): e.g. fmi2Terminated after a discarded step */
        uint32_t kind = take_u32(r);
        int value = 0, st;
        if (r->bad) return ST_ERROR;
        if (fmu.version != 2 || !fmu.boolean_status2) return missing("fmi2GetBooleanStatus");
        st = fmu.boolean_status2(fmu.c, (int)kind, &value);
        {
            uint32_t v = value ? 1u : 0u;
            emit(&v, 4);
        }
        return st;
    }
    default: server_log("unknown request %u", op); return ST_ERROR;
    }
}

static void serve(void) {
    char *req = NULL;
    size_t cap = 0;
    for (;;) {
        uint32_t head[2];
        int32_t result[2] = {0, ST_OK};
        int quit = 0;
        Reader all;
        if (get_all(head, 8) != 0) return; /* the master closed the channel */
        if (head[1] > cap) {
            cap = head[1];
            req = realloc(req, cap);
            if (!req) exit(71);
        }
        if (get_all(req, head[1]) != 0) return;
        all.p = req;
        all.end = req + head[1];
        all.bad = 0;
        out_len = 0;
        while (all.p < all.end && !quit) {
            uint32_t op = take_u32(&all), len = take_u32(&all);
            Reader one;
            int st;
            one.p = take(&all, len);
            one.end = one.p + len;
            one.bad = all.bad;
            if (all.bad) { server_log("malformed request"); result[1] = ST_ERROR; break; }
            running = result[0];
            st = run_one(op, &one, &quit);
            running = -1;
            if (one.bad && st <= ST_WARNING) { server_log("malformed request %u", op); st = ST_ERROR; }
            result[0]++;
            if (st > result[1]) result[1] = st;
            if (st > ST_WARNING) break;
        }
        frame(FRAME_REPLY, result, 8, out_buf, out_len);
        if (quit) return;
    }
}

/* Only write(2) on prepared bytes: safe in a signal handler, whatever state the FMU left memory in. */
static void died(uint32_t how, uint32_t code) {
    char buf[20];
    uint32_t head[2] = {FRAME_DIED, 12};
    int32_t at = running;
    memcpy(buf, head, 8);
    memcpy(buf + 8, &how, 4);
    memcpy(buf + 12, &code, 4);
    memcpy(buf + 16, &at, 4);
    if (WRITE(chan_out, buf, 20) < 0) return;
}

static void on_signal(int sig) {
    died(DIED_SIGNAL, (uint32_t)sig);
    signal(sig, SIG_DFL);
    raise(sig); /* the master still sees the signal as the cause of death */
}

static void on_exit_call(void) {
    if (running >= 0) died(DIED_EXIT, 0); /* exit() called by the FMU inside a call */
}

#ifdef _WIN32
static LONG WINAPI crashed(EXCEPTION_POINTERS *info) {
    /* An unhandled exception would start wine's debugger: report it on the channel and end here. */
    uint32_t code = (uint32_t)info->ExceptionRecord->ExceptionCode;
    died(DIED_EXCEPTION, code);
    running = -1;
    TerminateProcess(GetCurrentProcess(), code);
    return EXCEPTION_EXECUTE_HANDLER;
}
#endif

int main(int argc, char **argv) {
    (void)argc; (void)argv;
#ifdef _WIN32
    SetErrorMode(SEM_FAILCRITICALERRORS | SEM_NOGPFAULTERRORBOX);
    SetUnhandledExceptionFilter(crashed);
    _setmode(0, _O_BINARY);
    _setmode(1, _O_BINARY);
    chan_in = 0;
    chan_out = _dup(1);
    _dup2(2, 1);
    _setmode(chan_out, _O_BINARY);
    SetStdHandle(STD_OUTPUT_HANDLE, GetStdHandle(STD_ERROR_HANDLE));
#else
    {
        struct rlimit none = {0, 0};
        setrlimit(RLIMIT_CORE, &none); /* a crashing FMU leaves no core file behind */
        prctl(PR_SET_PDEATHSIG, SIGKILL); /* the master gone (even by SIGKILL): so is this process */
        if (argc > 1 && getppid() != (pid_t)atol(argv[1])) return 72;
        signal(SIGINT, SIG_IGN); /* Ctrl-C is the master's to handle */
    }
    chan_in = 0;
    chan_out = dup(1);
    dup2(2, 1);
#endif
    setvbuf(stdout, NULL, _IONBF, 0);
    signal(SIGABRT, on_signal);
#ifndef _WIN32 /* on Windows the exception filter reports these, with the exception's code */
    signal(SIGSEGV, on_signal);
    signal(SIGFPE, on_signal);
    signal(SIGILL, on_signal);
    signal(SIGBUS, on_signal);
#endif
    atexit(on_exit_call);
    serve();
    return 0;
}
