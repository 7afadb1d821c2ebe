/*
 * The FMI 3.0 co-simulation API around one model, shared by the native FMUs (included once by each,
 * through the FMI_COMMON macro of the generated header). The FMI 3.0 twin of fmi2_common.h: the
 * model file and its State are the same; only the API differs.
 *
 * Value references: FMI 3.0 wants them unique across types, so the generated header numbers the
 * variables 1..N in table order (0 is the independent variable `time`) and maps each one to its
 * type and its index in s.r / s.i / s.b (VR3_TYPE, VR3_INDEX).
 * No event mode, no clocks, no intermediate update, no early return: a fixed-step slave that
 * steps when asked, like the FMI 2.0 build. Functions of the other interface types are there (a
 * host may look every symbol up) and return fmi3Error with a message.
 */
#pragma once

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

/* model-side status codes: the same numbers as in FMI 2.0 */
enum { ST_OK = fmi3OK, ST_WARNING = fmi3Warning, ST_ERROR = fmi3Error };

/* math.pi of Python (M_PI is not in strict C99) */
#define PI 3.141592653589793

enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED };

typedef struct Instance Instance;

static void log_msg(Instance *c, int status, const char *fmt, ...);

#define STATE_MAGIC 0x50564933u /* "PVI3": a serialized state from another build is refused */

typedef struct {
    uint32_t magic;
    uint32_t size;
} StateHeader;

/* ---- provided by the model file ---- */
static void model_defaults(State *s);
static int model_exit_init(Instance *c);
static int model_do_step(Instance *c, double t, double h);
#ifdef MODEL_HAS_ME
/* model exchange (the generated header defines MODEL_HAS_ME and ME_NX for a model with states) */
static int model_me_init(Instance *c, double start);
static void model_me_get_x(Instance *c, double x[ME_NX]);
static void model_me_set_x(Instance *c, const double x[ME_NX]);
static void model_me_nominals(double n[ME_NX]);
static int model_me_derivatives(Instance *c, double dx[ME_NX]);
static int model_me_outputs(Instance *c);
static int model_me_event(Instance *c, double time, int *next_defined, double *next_time);
#endif

struct Instance {
    State s;
    double time;
    int phase;
    int logging;
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
    /* model exchange: instantiated as such, and whether the outputs need recomputing */
    int me;
    int stale;
};

static void log_msg(Instance *c, int status, const char *fmt, ...) {
    if (!c->logger) return;
    if (status == fmi3OK && !c->logging) return;
    char text[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    c->logger(c->env, (fmi3Status)status, status >= fmi3Error ? "logStatusError" : "logStatusWarning", text);
}

#define INSTANCE()                                                     \
    Instance *c = (Instance *)instance;                                \
    if (!c) return fmi3Error

/* What a function of another interface type or an unused feature answers. */
#define UNSUPPORTED(what)                                                  \
    {                                                                      \
        INSTANCE();                                                        \
        log_msg(c, fmi3Error, "%s is not supported by %s", what, MODEL_NAME); \
        return fmi3Error;                                                  \
    }

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t n, const fmi3String cats[]) {
    INSTANCE();
    (void)n;
    (void)cats;
    c->logging = loggingOn ? 1 : 0;
    return fmi3OK;
}

static Instance *new_instance(fmi3String instanceName, fmi3String token, fmi3Boolean loggingOn,
                              fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage, int me) {
    Instance probe;
    memset(&probe, 0, sizeof probe);
    probe.env = env;
    probe.logger = logMessage;
    if (!token || strcmp(token, MODEL_GUID) != 0) {
        log_msg(&probe, fmi3Error, "instantiation token %s does not match this binary's %s", token ? token : "(null)",
                MODEL_GUID);
        return NULL;
    }
    Instance *c = (Instance *)calloc(1, sizeof(Instance));
    if (!c) return NULL;
    c->env = env;
    c->logger = logMessage;
    c->logging = loggingOn ? 1 : 0;
    c->name = (char *)malloc(strlen(instanceName) + 1);
    if (!c->name) {
        free(c);
        return NULL;
    }
    strcpy(c->name, instanceName);
    c->me = me;
    model_defaults(&c->s);
    c->phase = PHASE_INSTANTIATED;
    return c;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String token, fmi3String resourcePath,
                                         fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed, const fmi3ValueReference required[],
                                         size_t nRequired, fmi3InstanceEnvironment env,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)earlyReturnAllowed, (void)required, (void)nRequired;
    (void)intermediateUpdate;
    if (!instanceName) return NULL;
    if (eventModeUsed) {
        if (logMessage) logMessage(env, fmi3Error, "logStatusError", MODEL_NAME " has no event mode (hasEventMode=false)");
        return NULL;
    }
    return new_instance(instanceName, token, loggingOn, env, logMessage, 0);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String token, fmi3String resourcePath,
                                          fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logMessage) {
    (void)resourcePath, (void)visible;
#ifdef MODEL_HAS_ME
    if (!instanceName) return NULL;
    return new_instance(instanceName, token, loggingOn, env, logMessage, 1);
#else
    (void)instanceName, (void)token, (void)loggingOn;
    if (logMessage) logMessage(env, fmi3Error, "logStatusError", MODEL_NAME " is a co-simulation FMU only");
    return NULL;
#endif
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String token, fmi3String resourcePath,
                                               fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lock, fmi3UnlockPreemptionCallback unlock) {
    (void)instanceName, (void)token, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lock, (void)unlock;
    if (logMessage) logMessage(env, fmi3Error, "logStatusError", MODEL_NAME " is a co-simulation FMU only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    Instance *c = (Instance *)instance;
    if (!c) return;
    free(c->name);
    free(c);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    INSTANCE();
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    if (c->phase != PHASE_INSTANTIATED) {
        log_msg(c, fmi3Error, "fmi3EnterInitializationMode is allowed only after fmi3InstantiateCoSimulation");
        return fmi3Error;
    }
    c->time = startTime;
    c->phase = PHASE_INIT;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    INSTANCE();
    if (c->phase != PHASE_INIT) {
        log_msg(c, fmi3Error, "fmi3ExitInitializationMode outside initialization mode");
        return fmi3Error;
    }
    int status = model_exit_init(c);
#ifdef MODEL_HAS_ME
    if (status <= ST_WARNING && c->me) status = model_me_init(c, c->time);
    c->stale = 1;
#endif
    if (status <= ST_WARNING) c->phase = PHASE_STEP;
    return (fmi3Status)status;
}

#ifndef MODEL_HAS_ME
fmi3Status fmi3EnterEventMode(fmi3Instance instance) { UNSUPPORTED("fmi3EnterEventMode"); }
#endif

fmi3Status fmi3Terminate(fmi3Instance instance) {
    INSTANCE();
    c->phase = PHASE_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    INSTANCE();
    model_defaults(&c->s);
    c->time = 0.0;
    c->phase = PHASE_INSTANTIATED;
    return fmi3OK;
}

/* ---- get/set ---- */

/* The index of `vr` in s.r / s.i / s.b if it is a variable of `type` ('R', 'I', 'B'; 'T' is time), else -1. */
static int lookup(Instance *c, const char *what, fmi3ValueReference vr, char type) {
    if (vr < N_VR3 && VR3_TYPE[vr] == type) return VR3_INDEX[vr];
    if (type == 'R' && vr == 0) return -2; /* time */
    log_msg(c, fmi3Error, "%s: no variable of this type with value reference %u", what, (unsigned)vr);
    return -1;
}

static fmi3Status check_settable(Instance *c, int kind, const char *name) {
    if (kind == K_OUTPUT || kind == K_LOCAL) {
        log_msg(c, fmi3Error, "%s is %s and cannot be set", name, kind == K_OUTPUT ? "an output" : "a local variable");
        return fmi3Error;
    }
    if (kind == K_FIXED && c->phase != PHASE_INSTANTIATED && c->phase != PHASE_INIT) {
        log_msg(c, fmi3Error, "%s is a fixed parameter: set it before fmi3ExitInitializationMode", name);
        return fmi3Error;
    }
    return fmi3OK;
}

static fmi3Status check_count(Instance *c, const char *what, size_t nvr, size_t nValues) {
    if (nValues < nvr) {
        log_msg(c, fmi3Error, "%s: %zu values for %zu value references (all variables are scalars)", what, nValues,
                nvr);
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 values[],
                          size_t nValues) {
    INSTANCE();
    if (check_count(c, "fmi3GetFloat64", nvr, nValues)) return fmi3Error;
#ifdef MODEL_HAS_ME
    if (c->me && c->stale && c->phase == PHASE_STEP) {
        int st = model_me_outputs(c);
        if (st > ST_WARNING) return (fmi3Status)st;
        c->stale = 0;
    }
#endif
    for (size_t k = 0; k < nvr; k++) {
        int i = lookup(c, "fmi3GetFloat64", vr[k], 'R');
        if (i == -1) return fmi3Error;
        values[k] = i == -2 ? c->time : c->s.r[i];
    }
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 values[],
                        size_t nValues) {
    INSTANCE();
    if (check_count(c, "fmi3GetInt32", nvr, nValues)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        int i = lookup(c, "fmi3GetInt32", vr[k], 'I');
        if (i < 0) return fmi3Error;
        values[k] = c->s.i[i];
    }
    return fmi3OK;
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean values[],
                          size_t nValues) {
    INSTANCE();
    if (check_count(c, "fmi3GetBoolean", nvr, nValues)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        int i = lookup(c, "fmi3GetBoolean", vr[k], 'B');
        if (i < 0) return fmi3Error;
        values[k] = c->s.b[i] ? fmi3True : fmi3False;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Float64 values[], size_t nValues) {
    INSTANCE();
    c->stale = 1;
    if (check_count(c, "fmi3SetFloat64", nvr, nValues)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        int i = lookup(c, "fmi3SetFloat64", vr[k], 'R');
        if (i == -2) log_msg(c, fmi3Error, "time is the independent variable and cannot be set");
        if (i < 0) return fmi3Error;
        if (check_settable(c, KIND_REAL[i], NAME_REAL[i])) return fmi3Error;
        c->s.r[i] = values[k];
        if (KIND_REAL[i] == K_FIXED || KIND_REAL[i] == K_TUNABLE) c->s.dirty = 1;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 values[],
                        size_t nValues) {
    INSTANCE();
    c->stale = 1;
    if (check_count(c, "fmi3SetInt32", nvr, nValues)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        int i = lookup(c, "fmi3SetInt32", vr[k], 'I');
        if (i < 0) return fmi3Error;
        if (check_settable(c, KIND_INT[i], NAME_INT[i])) return fmi3Error;
        c->s.i[i] = values[k];
        c->s.dirty = 1;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                          const fmi3Boolean values[], size_t nValues) {
    INSTANCE();
    c->stale = 1;
    if (check_count(c, "fmi3SetBoolean", nvr, nValues)) return fmi3Error;
    for (size_t k = 0; k < nvr; k++) {
        int i = lookup(c, "fmi3SetBoolean", vr[k], 'B');
        if (i < 0) return fmi3Error;
        if (check_settable(c, KIND_BOOL[i], NAME_BOOL[i])) return fmi3Error;
        c->s.b[i] = values[k] ? 1 : 0;
        c->s.dirty = 1;
    }
    return fmi3OK;
}

/* Types the models do not have: fine with no value references, an error with any. */
#define NO_VARIABLES(fn, ctype, constness)                                                                   \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, constness ctype values[], \
                  size_t nValues) {                                                                          \
        INSTANCE();                                                                                          \
        (void)vr, (void)values, (void)nValues;                                                               \
        if (nvr == 0) return fmi3OK;                                                                         \
        log_msg(c, fmi3Error, "%s: %s has no variables of this type", #fn, MODEL_NAME);                     \
        return fmi3Error;                                                                                    \
    }
#define NOTHING
NO_VARIABLES(fmi3GetFloat32, fmi3Float32, NOTHING)
NO_VARIABLES(fmi3GetInt8, fmi3Int8, NOTHING)
NO_VARIABLES(fmi3GetUInt8, fmi3UInt8, NOTHING)
NO_VARIABLES(fmi3GetInt16, fmi3Int16, NOTHING)
NO_VARIABLES(fmi3GetUInt16, fmi3UInt16, NOTHING)
NO_VARIABLES(fmi3GetUInt32, fmi3UInt32, NOTHING)
NO_VARIABLES(fmi3GetInt64, fmi3Int64, NOTHING)
NO_VARIABLES(fmi3GetUInt64, fmi3UInt64, NOTHING)
NO_VARIABLES(fmi3GetString, fmi3String, NOTHING)
NO_VARIABLES(fmi3SetFloat32, fmi3Float32, const)
NO_VARIABLES(fmi3SetInt8, fmi3Int8, const)
NO_VARIABLES(fmi3SetUInt8, fmi3UInt8, const)
NO_VARIABLES(fmi3SetInt16, fmi3Int16, const)
NO_VARIABLES(fmi3SetUInt16, fmi3UInt16, const)
NO_VARIABLES(fmi3SetUInt32, fmi3UInt32, const)
NO_VARIABLES(fmi3SetInt64, fmi3Int64, const)
NO_VARIABLES(fmi3SetUInt64, fmi3UInt64, const)
NO_VARIABLES(fmi3SetString, fmi3String, const)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                         fmi3Binary values[], size_t nValues) {
    (void)vr, (void)sizes, (void)values, (void)nValues;
    if (nvr == 0) return fmi3OK;
    UNSUPPORTED("fmi3GetBinary");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)vr, (void)sizes, (void)values, (void)nValues;
    if (nvr == 0) return fmi3OK;
    UNSUPPORTED("fmi3SetBinary");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    UNSUPPORTED("fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr, const fmi3Clock values[]) {
    (void)vr, (void)nvr, (void)values;
    UNSUPPORTED("fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr, (void)n;
    UNSUPPORTED("fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t e1[],
                                       fmi3ValueReference independents[], size_t e2[], fmi3DependencyKind kinds[],
                                       size_t n) {
    (void)dependent, (void)e1, (void)independents, (void)e2, (void)kinds, (void)n;
    UNSUPPORTED("fmi3GetVariableDependencies");
}

/* ---- FMU state: a copy of State and the time ---- */

typedef struct {
    State s;
    double time;
} Snapshot;

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *state) {
    INSTANCE();
    Snapshot *copy = *state ? (Snapshot *)*state : (Snapshot *)malloc(sizeof(Snapshot));
    if (!copy) {
        log_msg(c, fmi3Error, "out of memory for an FMU state");
        return fmi3Error;
    }
    copy->s = c->s;
    copy->time = c->time;
    *state = copy;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState state) {
    INSTANCE();
    if (!state) return fmi3Error;
    c->s = ((Snapshot *)state)->s;
    c->time = ((Snapshot *)state)->time;
    c->stale = 1;
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *state) {
    INSTANCE();
    if (state && *state) {
        free(*state);
        *state = NULL;
    }
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState state, size_t *size) {
    INSTANCE();
    (void)state;
    *size = sizeof(StateHeader) + sizeof(Snapshot);
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState state, fmi3Byte bytes[], size_t size) {
    INSTANCE();
    if (!state || size < sizeof(StateHeader) + sizeof(Snapshot)) {
        log_msg(c, fmi3Error, "fmi3SerializeFMUState: buffer of %zu bytes is too small", size);
        return fmi3Error;
    }
    StateHeader h = {STATE_MAGIC, (uint32_t)sizeof(Snapshot)};
    memcpy(bytes, &h, sizeof h);
    memcpy(bytes + sizeof h, state, sizeof(Snapshot));
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte bytes[], size_t size, fmi3FMUState *state) {
    INSTANCE();
    StateHeader h;
    if (size != sizeof h + sizeof(Snapshot)) goto bad;
    memcpy(&h, bytes, sizeof h);
    if (h.magic != STATE_MAGIC || h.size != sizeof(Snapshot)) goto bad;
    Snapshot *copy = (Snapshot *)malloc(sizeof(Snapshot));
    if (!copy) return fmi3Error;
    memcpy(copy, bytes + sizeof h, sizeof(Snapshot));
    *state = copy;
    return fmi3OK;
bad:
    log_msg(c, fmi3Error, "fmi3DeserializeFMUState: not a serialized %s state of this build", MODEL_NAME);
    return fmi3Error;
}

/* ---- what a fixed-step co-simulation slave without events does not provide ---- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[],
                                        size_t ns, fmi3Float64 sens[], size_t nsens) {
    (void)u, (void)nu, (void)k, (void)nk, (void)seed, (void)ns, (void)sens, (void)nsens;
    UNSUPPORTED("fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 seed[], size_t ns,
                                    fmi3Float64 sens[], size_t nsens) {
    (void)u, (void)nu, (void)k, (void)nk, (void)seed, (void)ns, (void)sens, (void)nsens;
    UNSUPPORTED("fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { UNSUPPORTED("fmi3EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { UNSUPPORTED("fmi3ExitConfigurationMode"); }

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier q[]) {
    (void)vr, (void)n, (void)intervals, (void)q;
    UNSUPPORTED("fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier q[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions, (void)q;
    UNSUPPORTED("fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 shifts[]) {
    (void)vr, (void)n, (void)shifts;
    UNSUPPORTED("fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions;
    UNSUPPORTED("fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                  const fmi3Float64 intervals[]) {
    (void)vr, (void)n, (void)intervals;
    UNSUPPORTED("fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions;
    UNSUPPORTED("fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                               const fmi3Float64 shifts[]) {
    (void)vr, (void)n, (void)shifts;
    UNSUPPORTED("fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr, (void)n, (void)counters, (void)resolutions;
    UNSUPPORTED("fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { UNSUPPORTED("fmi3EvaluateDiscreteStates"); }

#ifdef MODEL_HAS_ME
#define ME_INSTANCE(fn)                                                                   \
    INSTANCE();                                                                           \
    if (!c->me || c->phase != PHASE_STEP) {                                               \
        log_msg(c, fmi3Error, "%s: not a model-exchange instance after initialization", fn); \
        return fmi3Error;                                                                 \
    }

#define CHECK_NX(fn, n)                                                                   \
    if ((n) != ME_NX) {                                                                   \
        log_msg(c, fmi3Error, "%s: %zu states asked for, the model has %d", fn, (size_t)(n), ME_NX); \
        return fmi3Error;                                                                 \
    }

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    ME_INSTANCE("fmi3EnterEventMode");
    return fmi3OK;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    ME_INSTANCE("fmi3UpdateDiscreteStates");
    int defined = 0;
    double next = 0.0;
    int st = model_me_event(c, c->time, &defined, &next);
    c->stale = 1;
    *needUpdate = fmi3False;
    *terminate = fmi3False;
    *nominalsChanged = fmi3False;
    *valuesChanged = fmi3False;
    *nextEventTimeDefined = defined ? fmi3True : fmi3False;
    *nextEventTime = next;
    return (fmi3Status)st;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ME_INSTANCE("fmi3EnterContinuousTimeMode");
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    ME_INSTANCE("fmi3CompletedIntegratorStep");
    (void)noSetFMUStatePriorToCurrentPoint;
    *enterEventMode = fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ME_INSTANCE("fmi3SetTime");
    c->time = time;
    c->stale = 1;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n) {
    ME_INSTANCE("fmi3SetContinuousStates");
    CHECK_NX("fmi3SetContinuousStates", n);
    model_me_set_x(c, x);
    c->stale = 1;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t n) {
    ME_INSTANCE("fmi3GetContinuousStateDerivatives");
    CHECK_NX("fmi3GetContinuousStateDerivatives", n);
    return (fmi3Status)model_me_derivatives(c, dx);
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t n) {
    ME_INSTANCE("fmi3GetEventIndicators");
    (void)z;
    if (n == 0) return fmi3OK;
    log_msg(c, fmi3Error, "fmi3GetEventIndicators: %s has no event indicators", MODEL_NAME);
    return fmi3Error;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) {
    ME_INSTANCE("fmi3GetContinuousStates");
    CHECK_NX("fmi3GetContinuousStates", n);
    model_me_get_x(c, x);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t n) {
    ME_INSTANCE("fmi3GetNominalsOfContinuousStates");
    CHECK_NX("fmi3GetNominalsOfContinuousStates", n);
    model_me_nominals(nominals);
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    INSTANCE();
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    INSTANCE();
    *n = ME_NX;
    return fmi3OK;
}
#else
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextEventTimeDefined, fmi3Float64 *nextEventTime) {
    (void)needUpdate, (void)terminate, (void)nominalsChanged, (void)valuesChanged, (void)nextEventTimeDefined;
    (void)nextEventTime;
    UNSUPPORTED("fmi3UpdateDiscreteStates");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { UNSUPPORTED("fmi3EnterContinuousTimeMode"); }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    UNSUPPORTED("fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    UNSUPPORTED("fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n) {
    (void)x, (void)n;
    UNSUPPORTED("fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 dx[], size_t n) {
    (void)dx, (void)n;
    UNSUPPORTED("fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 z[], size_t n) {
    (void)z, (void)n;
    UNSUPPORTED("fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) {
    (void)x, (void)n;
    UNSUPPORTED("fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t n) {
    (void)nominals, (void)n;
    UNSUPPORTED("fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    INSTANCE();
    *n = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    INSTANCE();
    *n = 0;
    return fmi3OK;
}

#endif

fmi3Status fmi3EnterStepMode(fmi3Instance instance) { UNSUPPORTED("fmi3EnterStepMode (no event mode)"); }

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)vr, (void)orders, (void)values, (void)nValues;
    if (nvr == 0) return fmi3OK;
    UNSUPPORTED("fmi3GetOutputDerivatives");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference, (void)activationTime;
    UNSUPPORTED("fmi3ActivateModelPartition");
}

/* ---- co-simulation ---- */

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime) {
    INSTANCE();
    (void)noSetFMUStatePriorToCurrentPoint;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = c->time;
    if (c->phase != PHASE_STEP || c->me) {
        log_msg(c, fmi3Error, c->me ? "fmi3DoStep: instantiated for model exchange"
                                    : "fmi3DoStep outside step mode (call fmi3ExitInitializationMode first)");
        return fmi3Error;
    }
    int status = model_do_step(c, t, h);
    if (status <= ST_WARNING) {
        c->time = t + h;
        if (lastSuccessfulTime) *lastSuccessfulTime = c->time;
    }
    return (fmi3Status)status;
}
