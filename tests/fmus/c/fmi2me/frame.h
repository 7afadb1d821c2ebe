/* A minimal FMI 2.0 model-exchange frame for pvi-cosim's test FMUs (written for this project).
 *
 * A model file defines NVR, NX, NZ, GUID, the value references of its states and their derivatives
 * (STATE_VR, DER_VR: arrays of NX), the callbacks below, then includes this file. Every variable
 * lives in a per-type array indexed by its value reference; the continuous states are the Reals at
 * STATE_VR, so getting a state variable by name and fmi2GetContinuousStates agree.
 *   static void model_start(Inst *m);          start values (instantiate, reset)
 *   static void model_init(Inst *m);           after initialization: states from parameters
 *   static void model_derivatives(Inst *m);    writes r[DER_VR[i]] from time, states, inputs
 *   static void model_indicators(Inst *m, double z[]);  NZ event indicators
 *   static void model_event(Inst *m);          the discrete update at an event (may reset states,
 *                                              set values_changed, next_defined and next_time)
 *   static void model_calc(Inst *m);           outputs
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

typedef struct {
    double r[NVR];
    int i[NVR];
    int b[NVR];
    double time;
    int logging_on;
    int values_changed;
    int next_defined;
    double next_time;
    int terminate;
    char *name;
    fmi2CallbackFunctions cb;
} Inst;

static void model_start(Inst *m);
static void model_init(Inst *m);
static void model_derivatives(Inst *m);
static void model_indicators(Inst *m, double z[]);
static void model_event(Inst *m);
static void model_calc(Inst *m);

static void flog(Inst *m, fmi2Status st, const char *cat, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!m->logging_on || !m->cb.logger) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->name, st, cat, "%s", buf);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    (void)n; (void)cats;
    ((Inst *)c)->logging_on = on;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean on) {
    Inst *m;
    (void)res; (void)visible;
    if (type != fmi2ModelExchange || !guid || strcmp(guid, GUID) != 0) return NULL;
    m = calloc(1, sizeof *m);
    m->name = strdup(name ? name : "");
    m->cb = *cb;
    m->logging_on = on;
    model_start(m);
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Inst *m = c;
    if (!m) return;
    free(m->name);
    free(m);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) {
    Inst *m = c;
    (void)stopDef; (void)stop;
    m->time = start;
    if (tolDef) flog(m, fmi2OK, "logEvents", "tolerance %g", tol);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Inst *m = c;
    model_init(m);
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { model_start(c); return fmi2OK; }

#define CHECK_VR(k) if (vr[k] >= NVR) return fmi2Error

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = c;
    size_t k;
    model_derivatives(m);
    model_calc(m);
    for (k = 0; k < n; k++) { CHECK_VR(k); v[k] = m->r[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Inst *m = c;
    size_t k;
    model_calc(m);
    for (k = 0; k < n; k++) { CHECK_VR(k); v[k] = m->i[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Inst *m = c;
    size_t k;
    model_calc(m);
    for (k = 0; k < n; k++) { CHECK_VR(k); v[k] = m->b[vr[k]]; }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    (void)c; (void)vr; (void)n; (void)v; return fmi2Error;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Inst *m = c;
    size_t k;
    for (k = 0; k < n; k++) { CHECK_VR(k); m->r[vr[k]] = v[k]; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Inst *m = c;
    size_t k;
    for (k = 0; k < n; k++) { CHECK_VR(k); m->i[vr[k]] = v[k]; }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    Inst *m = c;
    size_t k;
    for (k = 0; k < n; k++) { CHECK_VR(k); m->b[vr[k]] = v[k] ? 1 : 0; }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    (void)c; (void)vr; (void)n; (void)v; return fmi2Error;
}

/* ---- model exchange ---- */

fmi2Status fmi2EnterEventMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *info) {
    Inst *m = c;
    m->values_changed = 0;
    model_event(m);
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = m->terminate ? fmi2True : fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = m->values_changed ? fmi2True : fmi2False;
    info->nextEventTimeDefined = m->next_defined ? fmi2True : fmi2False;
    info->nextEventTime = m->next_time;
    flog(m, fmi2OK, "logEvents", "event at t=%g", m->time);
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noPrior, fmi2Boolean *enterEvent,
                                       fmi2Boolean *terminate) {
    (void)c; (void)noPrior;
    *enterEvent = fmi2False;
    *terminate = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Inst *)c)->time = t; return fmi2OK; }

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    Inst *m = c;
    size_t k;
    if (nx != NX) return fmi2Error;
    for (k = 0; k < nx; k++) m->r[STATE_VR[k]] = x[k];
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    Inst *m = c;
    size_t k;
    if (nx != NX) return fmi2Error;
    for (k = 0; k < nx; k++) x[k] = m->r[STATE_VR[k]];
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) {
    Inst *m = c;
    size_t k;
    if (nx != NX) return fmi2Error;
    model_derivatives(m);
    for (k = 0; k < nx; k++) dx[k] = m->r[DER_VR[k]];
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) {
    if (nz != NZ) return fmi2Error;
    if (nz) model_indicators(c, z);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    size_t k;
    (void)c;
    for (k = 0; k < nx; k++) x[k] = 1.0;
    return fmi2OK;
}

/* ---- not supported: FMU state, derivatives ---- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)c; (void)s; (void)n; return fmi2Error;
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)c; (void)s; (void)b; (void)n; return fmi2Error;
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    (void)c; (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz; return fmi2Error;
}
