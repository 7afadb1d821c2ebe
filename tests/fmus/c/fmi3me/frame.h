/* A minimal FMI 3.0 model-exchange frame for pvi-cosim's test FMUs (written for this project).
 *
 * The same contract as ../fmi2me/frame.h (NVR, NX, NZ, STATE_VR, DER_VR and the model callbacks;
 * the model bodies in ../me/ serve both), with TOKEN for the instantiation token. Float64 variables
 * live in r[], Int32 in i[], Boolean in b[]; value references are unique across the types, and
 * TIME_VR (100) is the independent variable `time`. ../stubs.c (with ME_FRAME) supplies the
 * co-simulation entry points and the other types, as errors.
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

#define TIME_VR 100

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
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
} Inst;

static void model_start(Inst *m);
static void model_init(Inst *m);
static void model_derivatives(Inst *m);
static void model_indicators(Inst *m, double z[]);
static void model_event(Inst *m);
static void model_calc(Inst *m);

static void flog(Inst *m, fmi3Status st, const char *cat, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!m->logging_on || !m->logger) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->logger(m->env, st, cat, buf);
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    (void)n; (void)cats;
    ((Inst *)c)->logging_on = on;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible,
                                          fmi3Boolean on, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logger) {
    Inst *m;
    (void)res; (void)visible;
    if (!token || strcmp(token, TOKEN) != 0) return NULL;
    m = calloc(1, sizeof *m);
    m->name = strdup(name ? name : "");
    m->env = env;
    m->logger = logger;
    m->logging_on = on;
    model_start(m);
    return m;
}

void fmi3FreeInstance(fmi3Instance c) {
    Inst *m = c;
    if (!m) return;
    free(m->name);
    free(m);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
        fmi3Float64 start, fmi3Boolean stopDef, fmi3Float64 stop) {
    Inst *m = c;
    (void)stopDef; (void)stop;
    m->time = start;
    if (tolDef) flog(m, fmi3OK, "logEvents", "tolerance %g", tol);
    return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { model_init(c); return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { model_start(c); return fmi3OK; }

fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    model_derivatives(m);
    model_calc(m);
    for (k = 0; k < nvr; k++) {
        if (vr[k] == TIME_VR) { v[k] = m->time; continue; }
        if (vr[k] >= NVR) return fmi3Error;
        v[k] = m->r[vr[k]];
    }
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[],
                          size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; m->r[vr[k]] = v[k]; }
    return fmi3OK;
}
fmi3Status fmi3GetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    model_calc(m);
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; v[k] = m->i[vr[k]]; }
    return fmi3OK;
}
fmi3Status fmi3SetInt32(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Int32 v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; m->i[vr[k]] = v[k]; }
    return fmi3OK;
}
fmi3Status fmi3GetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    model_calc(m);
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; v[k] = m->b[vr[k]]; }
    return fmi3OK;
}
fmi3Status fmi3SetBoolean(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean v[],
                          size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; m->b[vr[k]] = v[k]; }
    return fmi3OK;
}

/* ---- model exchange ---- */

fmi3Status fmi3EnterEventMode(fmi3Instance c) { (void)c; return fmi3OK; }

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *needUpdate, fmi3Boolean *terminate,
                                    fmi3Boolean *nominalsChanged, fmi3Boolean *valuesChanged,
                                    fmi3Boolean *nextDefined, fmi3Float64 *nextTime) {
    Inst *m = c;
    m->values_changed = 0;
    model_event(m);
    *needUpdate = fmi3False;
    *terminate = m->terminate ? fmi3True : fmi3False;
    *nominalsChanged = fmi3False;
    *valuesChanged = m->values_changed ? fmi3True : fmi3False;
    *nextDefined = m->next_defined ? fmi3True : fmi3False;
    *nextTime = m->next_time;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) { (void)c; return fmi3OK; }

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noPrior, fmi3Boolean *enterEvent,
                                       fmi3Boolean *terminate) {
    (void)c; (void)noPrior;
    *enterEvent = fmi3False;
    *terminate = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 t) { ((Inst *)c)->time = t; return fmi3OK; }

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 x[], size_t nx) {
    Inst *m = c; size_t k;
    if (nx != NX) return fmi3Error;
    for (k = 0; k < nx; k++) m->r[STATE_VR[k]] = x[k];
    return fmi3OK;
}
fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    Inst *m = c; size_t k;
    if (nx != NX) return fmi3Error;
    for (k = 0; k < nx; k++) x[k] = m->r[STATE_VR[k]];
    return fmi3OK;
}
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 dx[], size_t nx) {
    Inst *m = c; size_t k;
    if (nx != NX) return fmi3Error;
    model_derivatives(m);
    for (k = 0; k < nx; k++) dx[k] = m->r[DER_VR[k]];
    return fmi3OK;
}
fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 z[], size_t nz) {
    if (nz != NZ) return fmi3Error;
    if (nz) model_indicators(c, z);
    return fmi3OK;
}
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 x[], size_t nx) {
    size_t k;
    (void)c;
    for (k = 0; k < nx; k++) x[k] = 1.0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *n) { (void)c; *n = NZ; return fmi3OK; }
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *n) { (void)c; *n = NX; return fmi3OK; }
