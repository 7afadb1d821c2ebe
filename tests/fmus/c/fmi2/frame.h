/* A minimal FMI 2.0 co-simulation frame for pvi-cosim's test FMUs (written for this project).
 *
 * A model file defines NVR, GUID, the callbacks below, then includes this file. Every variable
 * lives in a per-type array indexed by its value reference, so one vr space serves all types.
 *   static void model_start(Inst *m);                 start values
 *   static void model_calc(Inst *m);                  outputs from inputs and parameters
 *   static int  model_step(Inst *m, double t, double h);  0 = ok, MODEL_TERMINATE = the model ends
 *       the simulation (fmi2Discard, then fmi2GetBooleanStatus(fmi2Terminated) is true), else fmi2Error
 * Optional: MODEL_INSTANTIATE_CHECK names an `int f(void)` that may refuse an instance (0: fmi2Instantiate
 * returns NULL), MODEL_FREE_HOOK a `void f(void)` called when an instance so admitted is freed.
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
    char *s[NVR];
    double time;
    int logging_on;
    int terminated;
    char *name;
    fmi2CallbackFunctions cb;
} Inst;

#define MODEL_TERMINATE 2

static void model_start(Inst *m);
static void model_calc(Inst *m);
static int model_step(Inst *m, double t, double h);
#ifdef MODEL_END_HOOKS  /* a model that misbehaves when it is ended defines model_terminate/model_free */
static void model_terminate(Inst *m);
static void model_free(Inst *m);
#else
static void model_terminate(Inst *m) { (void)m; }
static void model_free(Inst *m) { (void)m; }
#endif

static void flog(Inst *m, fmi2Status st, const char *cat, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!m->logging_on || !m->cb.logger) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->cb.logger(m->cb.componentEnvironment, m->name, st, cat, "%s", buf);
}

static void set_str(Inst *m, unsigned vr, const char *v) {
    free(m->s[vr]);
    m->s[vr] = v ? strdup(v) : NULL;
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
    if (type != fmi2CoSimulation || !guid || strcmp(guid, GUID) != 0) return NULL;
    m = calloc(1, sizeof *m);
    m->name = strdup(name ? name : "");
    m->cb = *cb;
    m->logging_on = on;
    model_start(m);
#ifdef MODEL_INSTANTIATE_CHECK
    if (!MODEL_INSTANTIATE_CHECK()) {
        m->logging_on = 1;
        flog(m, fmi2Error, "logStatusError", "refused: this FMU can be instantiated only once per process");
        free(m->name);
        free(m);
        return NULL;
    }
#endif
    flog(m, fmi2OK, "logEvents", "instantiated");
    return m;
}

void fmi2FreeInstance(fmi2Component c) {
    Inst *m = c;
    int k;
    if (!m) return;
    model_free(m);
    for (k = 0; k < NVR; k++) free(m->s[k]);
    free(m->name);
    free(m);
#ifdef MODEL_FREE_HOOK
    MODEL_FREE_HOOK();
#endif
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
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { model_calc(c); return fmi2OK; }
fmi2Status fmi2Terminate(fmi2Component c) { model_terminate(c); return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { model_start(c); return fmi2OK; }

#define CHECK_VR(k) if (vr[k] >= NVR) return fmi2Error

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Inst *m = c;
    size_t k;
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
    Inst *m = c;
    size_t k;
    for (k = 0; k < n; k++) { CHECK_VR(k); v[k] = m->s[vr[k]] ? m->s[vr[k]] : ""; }
    return fmi2OK;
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
    Inst *m = c;
    size_t k;
    for (k = 0; k < n; k++) { CHECK_VR(k); set_str(m, vr[k], v[k]); }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior) {
    Inst *m = c;
    int rc;
    (void)noPrior;
    if (m->terminated) return fmi2Error;
    rc = model_step(m, t, h);
    if (rc == MODEL_TERMINATE) {
        m->terminated = 1;
        flog(m, fmi2Discard, "logEvents", "the model ends the simulation at t=%g", t);
        return fmi2Discard;
    }
    if (rc != 0) {
        flog(m, fmi2Error, "logStatusError", "step from t=%g failed", t);
        return fmi2Error;
    }
    m->time = t + h;
    flog(m, fmi2OK, "logEvents", "stepped to t=%g", m->time);
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) {
    (void)c; (void)s; *v = fmi2OK; return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) {
    Inst *m = c;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = m->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) {
    (void)c; (void)s; (void)v; return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) {
    if (s != fmi2Terminated) return fmi2Discard;
    *v = ((Inst *)c)->terminated ? fmi2True : fmi2False;
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) {
    (void)c; (void)s; (void)v; return fmi2Discard;
}
