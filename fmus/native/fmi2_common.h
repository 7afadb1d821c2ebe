/*
 * The FMI 2.0 co-simulation API around one model, shared by the native FMUs (included once by each,
 * through the FMI_COMMON macro of the generated header; fmi3_common.h is the FMI 3.0 twin).
 *
 * The model file includes, before this header:
 *   - its generated <model>_vars.h (pvi_cosim/toolchain/native_models.py, from the same table as modelDescription.xml):
 *     MODEL_NAME, MODEL_GUID, the enums R_*, I_*, B_*, N_REAL, N_INT, N_BOOL, start values and kinds;
 *   - `State`, a plain struct whose first members are STATE_VARIABLES: everything the model needs,
 *     by value, so that fmi2GetFMUstate/fmi2SerializeFMUstate are a copy of it;
 *   - model_defaults(State *), model_exit_init(Instance *), model_do_step(Instance *, t, h), the
 *     last two returning ST_OK, ST_WARNING or ST_ERROR (the same numbers in FMI 2.0 and 3.0).
 * Variables live in s.r / s.i / s.b indexed by value reference. Setting a parameter sets s.dirty,
 * so the model can re-derive its coefficients at the next doStep, as the Python FMUs do.
 */
#pragma once

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

/* model-side status codes: fmi2OK, fmi2Warning, fmi2Error */
enum { ST_OK = fmi2OK, ST_WARNING = fmi2Warning, ST_ERROR = fmi2Error };

/* math.pi of Python (M_PI is not in strict C99) */
#define PI 3.141592653589793

enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED };

typedef struct Instance Instance;

static void log_msg(Instance *c, int status, const char *fmt, ...);

#define STATE_MAGIC 0x50564931u /* "PVI1": a serialized state from another build is refused */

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
    int phase;
    int logging;
    char *name;
    fmi2CallbackFunctions cb;
    /* model exchange: instantiated as such, the time, and whether the outputs need recomputing */
    int me;
    double time;
    int stale;
};

static void log_msg(Instance *c, int status, const char *fmt, ...) {
    if (!c->cb.logger) return;
    if (status == fmi2OK && !c->logging) return;
    char text[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    const char *category = status >= fmi2Error ? "logStatusError" : "logStatusWarning";
    /* the message goes through "%s" so that a '%' in it is not read as a format by the host */
    c->cb.logger(c->cb.componentEnvironment, c->name, (fmi2Status)status, category, "%s", text);
}

#define INSTANCE(fn)                                                   \
    Instance *c = (Instance *)component;                               \
    if (!c) return fmi2Error;                                          \
    (void)#fn

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean loggingOn, size_t n, const fmi2String cats[]) {
    INSTANCE(fmi2SetDebugLogging);
    (void)n;
    (void)cats;
    c->logging = loggingOn ? 1 : 0;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)location;
    (void)visible;
    if (!functions || !instanceName) return NULL;
    Instance probe;
    memset(&probe, 0, sizeof probe);
    probe.cb = *functions;
    probe.name = (char *)instanceName;
#ifdef MODEL_HAS_ME
    if (fmuType != fmi2CoSimulation && fmuType != fmi2ModelExchange) return NULL;
#else
    if (fmuType != fmi2CoSimulation) {
        log_msg(&probe, fmi2Error, "%s is a co-simulation FMU only", MODEL_NAME);
        return NULL;
    }
#endif
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        log_msg(&probe, fmi2Error, "GUID %s does not match this binary's %s", guid ? guid : "(null)", MODEL_GUID);
        return NULL;
    }
    Instance *c = (Instance *)calloc(1, sizeof(Instance));
    if (!c) return NULL;
    c->cb = *functions;
    c->logging = loggingOn ? 1 : 0;
    c->name = (char *)malloc(strlen(instanceName) + 1);
    if (!c->name) {
        free(c);
        return NULL;
    }
    strcpy(c->name, instanceName);
    c->me = fmuType == fmi2ModelExchange;
    model_defaults(&c->s);
    c->phase = PHASE_INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component component) {
    Instance *c = (Instance *)component;
    if (!c) return;
    free(c->name);
    free(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    INSTANCE(fmi2SetupExperiment);
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    if (c->phase != PHASE_INSTANTIATED) {
        log_msg(c, fmi2Error, "fmi2SetupExperiment is allowed only after fmi2Instantiate");
        return fmi2Error;
    }
    c->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component) {
    INSTANCE(fmi2EnterInitializationMode);
    if (c->phase != PHASE_INSTANTIATED) {
        log_msg(c, fmi2Error, "fmi2EnterInitializationMode is allowed only after fmi2Instantiate");
        return fmi2Error;
    }
    c->phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component) {
    INSTANCE(fmi2ExitInitializationMode);
    if (c->phase != PHASE_INIT) {
        log_msg(c, fmi2Error, "fmi2ExitInitializationMode outside initialization mode");
        return fmi2Error;
    }
    int status = model_exit_init(c);
#ifdef MODEL_HAS_ME
    if (status <= ST_WARNING && c->me) status = model_me_init(c, c->time);
    c->stale = 1;
#endif
    if (status <= ST_WARNING) c->phase = PHASE_STEP;
    return (fmi2Status)status;
}

fmi2Status fmi2Terminate(fmi2Component component) {
    INSTANCE(fmi2Terminate);
    c->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component component) {
    INSTANCE(fmi2Reset);
    model_defaults(&c->s);
    c->phase = PHASE_INSTANTIATED;
    return fmi2OK;
}

/* ---- get/set ---- */

static fmi2Status check_vr(Instance *c, const char *what, fmi2ValueReference vr, int count) {
    if ((int)vr >= count) {
        log_msg(c, fmi2Error, "%s: no variable with value reference %u", what, (unsigned)vr);
        return fmi2Error;
    }
    return fmi2OK;
}

static fmi2Status check_settable(Instance *c, int kind, const char *name) {
    if (kind == K_OUTPUT || kind == K_LOCAL) {
        log_msg(c, fmi2Error, "%s is %s and cannot be set", name, kind == K_OUTPUT ? "an output" : "a local variable");
        return fmi2Error;
    }
    if (kind == K_FIXED && c->phase != PHASE_INSTANTIATED && c->phase != PHASE_INIT) {
        log_msg(c, fmi2Error, "%s is a fixed parameter: set it before fmi2ExitInitializationMode", name);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    INSTANCE(fmi2GetReal);
#ifdef MODEL_HAS_ME
    if (c->me && c->stale && c->phase == PHASE_STEP) {
        int st = model_me_outputs(c);
        if (st > ST_WARNING) return (fmi2Status)st;
        c->stale = 0;
    }
#endif
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(c, "fmi2GetReal", vr[k], N_REAL)) return fmi2Error;
        value[k] = c->s.r[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    INSTANCE(fmi2GetInteger);
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(c, "fmi2GetInteger", vr[k], N_INT)) return fmi2Error;
        value[k] = c->s.i[vr[k]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    INSTANCE(fmi2GetBoolean);
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(c, "fmi2GetBoolean", vr[k], N_BOOL)) return fmi2Error;
        value[k] = c->s.b[vr[k]] ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    INSTANCE(fmi2GetString);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg(c, fmi2Error, "%s has no String variables", MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    INSTANCE(fmi2SetReal);
    c->stale = 1;
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(c, "fmi2SetReal", vr[k], N_REAL)) return fmi2Error;
        int kind = KIND_REAL[vr[k]];
        if (check_settable(c, kind, NAME_REAL[vr[k]])) return fmi2Error;
        c->s.r[vr[k]] = value[k];
        if (kind == K_FIXED || kind == K_TUNABLE) c->s.dirty = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    INSTANCE(fmi2SetInteger);
    c->stale = 1;
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(c, "fmi2SetInteger", vr[k], N_INT)) return fmi2Error;
        if (check_settable(c, KIND_INT[vr[k]], NAME_INT[vr[k]])) return fmi2Error;
        c->s.i[vr[k]] = value[k];
        c->s.dirty = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    INSTANCE(fmi2SetBoolean);
    c->stale = 1;
    for (size_t k = 0; k < nvr; k++) {
        if (check_vr(c, "fmi2SetBoolean", vr[k], N_BOOL)) return fmi2Error;
        if (check_settable(c, KIND_BOOL[vr[k]], NAME_BOOL[vr[k]])) return fmi2Error;
        c->s.b[vr[k]] = value[k] ? 1 : 0;
        c->s.dirty = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    INSTANCE(fmi2SetString);
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg(c, fmi2Error, "%s has no String variables", MODEL_NAME);
    return fmi2Error;
}

/* ---- FMU state: a copy of State ---- */

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *state) {
    INSTANCE(fmi2GetFMUstate);
    State *copy = *state ? (State *)*state : (State *)malloc(sizeof(State));
    if (!copy) {
        log_msg(c, fmi2Error, "out of memory for an FMU state");
        return fmi2Error;
    }
    *copy = c->s;
    *state = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate state) {
    INSTANCE(fmi2SetFMUstate);
    if (!state) return fmi2Error;
    c->s = *(State *)state;
    c->stale = 1;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *state) {
    INSTANCE(fmi2FreeFMUstate);
    if (state && *state) {
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate state, size_t *size) {
    INSTANCE(fmi2SerializedFMUstateSize);
    (void)state;
    *size = sizeof(StateHeader) + sizeof(State);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    INSTANCE(fmi2SerializeFMUstate);
    if (!state || size < sizeof(StateHeader) + sizeof(State)) {
        log_msg(c, fmi2Error, "fmi2SerializeFMUstate: buffer of %zu bytes is too small", size);
        return fmi2Error;
    }
    StateHeader h = {STATE_MAGIC, (uint32_t)sizeof(State)};
    memcpy(bytes, &h, sizeof h);
    memcpy(bytes + sizeof h, state, sizeof(State));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    INSTANCE(fmi2DeSerializeFMUstate);
    StateHeader h;
    if (size != sizeof h + sizeof(State)) goto bad;
    memcpy(&h, bytes, sizeof h);
    if (h.magic != STATE_MAGIC || h.size != sizeof(State)) goto bad;
    State *copy = (State *)malloc(sizeof(State));
    if (!copy) return fmi2Error;
    memcpy(copy, bytes + sizeof h, sizeof(State));
    *state = copy;
    return fmi2OK;
bad:
    log_msg(c, fmi2Error, "fmi2DeSerializeFMUstate: not a serialized %s state of this build", MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component component, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    INSTANCE(fmi2GetDirectionalDerivative);
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    log_msg(c, fmi2Error, "%s does not provide directional derivatives", MODEL_NAME);
    return fmi2Error;
}

/* ---- co-simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    INSTANCE(fmi2SetRealInputDerivatives);
    (void)vr, (void)order, (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg(c, fmi2Error, "%s does not take input derivatives (canInterpolateInputs=false)", MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component component, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    INSTANCE(fmi2GetRealOutputDerivatives);
    (void)vr, (void)order, (void)value;
    if (nvr == 0) return fmi2OK;
    log_msg(c, fmi2Error, "%s does not provide output derivatives", MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    INSTANCE(fmi2DoStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    if (c->phase != PHASE_STEP || c->me) {
        log_msg(c, fmi2Error, c->me ? "fmi2DoStep: instantiated for model exchange"
                                    : "fmi2DoStep outside step mode (call fmi2ExitInitializationMode first)");
        return fmi2Error;
    }
    return (fmi2Status)model_do_step(c, t, h);
}

fmi2Status fmi2CancelStep(fmi2Component component) {
    INSTANCE(fmi2CancelStep);
    log_msg(c, fmi2Error, "fmi2CancelStep: doStep never runs asynchronously");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s, fmi2Status *value) {
    INSTANCE(fmi2GetStatus);
    (void)s;
    *value = fmi2OK;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s, fmi2Real *value) {
    INSTANCE(fmi2GetRealStatus);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s, fmi2Integer *value) {
    INSTANCE(fmi2GetIntegerStatus);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s, fmi2Boolean *value) {
    INSTANCE(fmi2GetBooleanStatus);
    (void)s;
    (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s, fmi2String *value) {
    INSTANCE(fmi2GetStringStatus);
    (void)s;
    (void)value;
    return fmi2Discard;
}

/* ---- model exchange ---- */

#ifdef MODEL_HAS_ME
#define ME_INSTANCE(fn)                                                              \
    INSTANCE(fn);                                                                    \
    if (!c->me || c->phase != PHASE_STEP) {                                          \
        log_msg(c, fmi2Error, "%s: not a model-exchange instance after initialization", #fn); \
        return fmi2Error;                                                            \
    }

#define CHECK_NX(fn, n)                                                              \
    if ((n) != ME_NX) {                                                              \
        log_msg(c, fmi2Error, "%s: %zu states asked for, the model has %d", #fn, (size_t)(n), ME_NX); \
        return fmi2Error;                                                            \
    }

fmi2Status fmi2EnterEventMode(fmi2Component component) {
    ME_INSTANCE(fmi2EnterEventMode);
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component component, fmi2EventInfo *info) {
    ME_INSTANCE(fmi2NewDiscreteStates);
    int defined = 0;
    double next = 0.0;
    int st = model_me_event(c, c->time, &defined, &next);
    c->stale = 1;
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = defined ? fmi2True : fmi2False;
    info->nextEventTime = next;
    return (fmi2Status)st;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component component) {
    ME_INSTANCE(fmi2EnterContinuousTimeMode);
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component component, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    ME_INSTANCE(fmi2CompletedIntegratorStep);
    (void)noSetFMUStatePriorToCurrentPoint;
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component component, fmi2Real time) {
    ME_INSTANCE(fmi2SetTime);
    c->time = time;
    c->stale = 1;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component component, const fmi2Real x[], size_t nx) {
    ME_INSTANCE(fmi2SetContinuousStates);
    CHECK_NX(fmi2SetContinuousStates, nx);
    model_me_set_x(c, x);
    c->stale = 1;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component component, fmi2Real derivatives[], size_t nx) {
    ME_INSTANCE(fmi2GetDerivatives);
    CHECK_NX(fmi2GetDerivatives, nx);
    return (fmi2Status)model_me_derivatives(c, derivatives);
}

fmi2Status fmi2GetEventIndicators(fmi2Component component, fmi2Real eventIndicators[], size_t ni) {
    ME_INSTANCE(fmi2GetEventIndicators);
    (void)eventIndicators;
    if (ni == 0) return fmi2OK;
    log_msg(c, fmi2Error, "fmi2GetEventIndicators: %s has no event indicators", MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2GetContinuousStates(fmi2Component component, fmi2Real x[], size_t nx) {
    ME_INSTANCE(fmi2GetContinuousStates);
    CHECK_NX(fmi2GetContinuousStates, nx);
    model_me_get_x(c, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component component, fmi2Real x_nominal[], size_t nx) {
    ME_INSTANCE(fmi2GetNominalsOfContinuousStates);
    CHECK_NX(fmi2GetNominalsOfContinuousStates, nx);
    model_me_nominals(x_nominal);
    return fmi2OK;
}
#endif
