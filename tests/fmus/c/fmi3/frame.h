/* A minimal FMI 3.0 co-simulation frame for pvi-cosim's test FMUs (written for this project).
 *
 * As in ../fmi2/frame.h: the model file defines NVR, TOKEN and three callbacks, then includes this
 * file; each type has its own array indexed by value reference. Value reference 0 is `time`.
 * The FMU never asks for event mode: with eventModeUsed = false it handles its events inside
 * fmi3DoStep, as the standard requires of every co-simulation FMU. model_step returns 0 (ok),
 * MODEL_TERMINATE (the step completes and sets terminateSimulation) or anything else (fmi3Error).
 * A model with array variables defines MODEL_SIZES, the element count per value reference (an
 * array's elements live in the slots from its value reference on).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

typedef struct {
    fmi3Float32 f32[NVR];
    fmi3Float64 f64[NVR];
    fmi3Int8 i8[NVR];
    fmi3UInt8 u8[NVR];
    fmi3Int16 i16[NVR];
    fmi3UInt16 u16[NVR];
    fmi3Int32 i32[NVR];
    fmi3UInt32 u32[NVR];
    fmi3Int64 i64[NVR];
    fmi3UInt64 u64[NVR];
    fmi3Boolean b[NVR];
    char *s[NVR];
    fmi3Byte *bin[NVR];
    size_t bin_len[NVR];
    double time;
    int logging_on;
    char *name;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback logger;
} Inst;

#define MODEL_TERMINATE 2
#ifdef MODEL_SIZES
static const size_t vr_size[NVR] = MODEL_SIZES;
#define VR_SIZE(vr) vr_size[vr]
#else
#define VR_SIZE(vr) 1
#endif

static void model_start(Inst *m);
static void model_calc(Inst *m);
static int model_step(Inst *m, double t, double h);

static void flog(Inst *m, fmi3Status st, const char *cat, const char *fmt, ...) {
    char buf[512];
    va_list ap;
    if (!m->logging_on || !m->logger) return;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    m->logger(m->env, st, cat, buf);
}

static void set_str(Inst *m, unsigned vr, const char *v) {
    free(m->s[vr]);
    m->s[vr] = v ? strdup(v) : NULL;
}

static void set_bin(Inst *m, unsigned vr, const fmi3Byte *v, size_t n) {
    free(m->bin[vr]);
    m->bin[vr] = malloc(n ? n : 1);
    if (n) memcpy(m->bin[vr], v, n);
    m->bin_len[vr] = n;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cats[]) {
    (void)n; (void)cats;
    ((Inst *)c)->logging_on = on;
    return fmi3OK;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res,
        fmi3Boolean visible, fmi3Boolean on, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturn,
        const fmi3ValueReference req[], size_t nreq, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logger, fmi3IntermediateUpdateCallback iu) {
    Inst *m;
    (void)res; (void)visible; (void)eventModeUsed; (void)earlyReturn; (void)req; (void)nreq; (void)iu;
    if (!token || strcmp(token, TOKEN) != 0) return NULL;
    m = calloc(1, sizeof *m);
    m->name = strdup(name ? name : "");
    m->env = env;
    m->logger = logger;
    m->logging_on = on;
    model_start(m);
    flog(m, fmi3OK, "logEvents", "instantiated");
    return m;
}

void fmi3FreeInstance(fmi3Instance c) {
    Inst *m = c;
    int k;
    if (!m) return;
    for (k = 0; k < NVR; k++) { free(m->s[k]); free(m->bin[k]); }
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
fmi3Status fmi3ExitInitializationMode(fmi3Instance c) { model_calc(c); return fmi3OK; }
fmi3Status fmi3EnterStepMode(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance c) { (void)c; return fmi3OK; }
fmi3Status fmi3Reset(fmi3Instance c) { model_start(c); return fmi3OK; }

#define ACCESS(T, F)                                                                          \
fmi3Status fmi3Get##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,              \
                      fmi3##T v[], size_t nv) {                                               \
    Inst *m = c; size_t k, i, j = 0;                                                          \
    model_calc(m);                                                                            \
    for (k = 0; k < nvr; k++) {                                                               \
        if (vr[k] >= NVR || j + VR_SIZE(vr[k]) > nv) return fmi3Error;                        \
        for (i = 0; i < VR_SIZE(vr[k]); i++) v[j++] = m->F[vr[k] + i];                        \
    }                                                                                         \
    return j == nv ? fmi3OK : fmi3Error;                                                      \
}                                                                                             \
fmi3Status fmi3Set##T(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,              \
                      const fmi3##T v[], size_t nv) {                                         \
    Inst *m = c; size_t k, i, j = 0;                                                          \
    for (k = 0; k < nvr; k++) {                                                               \
        if (vr[k] >= NVR || j + VR_SIZE(vr[k]) > nv) return fmi3Error;                        \
        for (i = 0; i < VR_SIZE(vr[k]); i++) m->F[vr[k] + i] = v[j++];                        \
    }                                                                                         \
    return j == nv ? fmi3OK : fmi3Error;                                                      \
}

ACCESS(Float32, f32)
ACCESS(Float64, f64)
ACCESS(Int8, i8)
ACCESS(UInt8, u8)
ACCESS(Int16, i16)
ACCESS(UInt16, u16)
ACCESS(Int32, i32)
ACCESS(UInt32, u32)
ACCESS(Int64, i64)
ACCESS(UInt64, u64)
ACCESS(Boolean, b)

fmi3Status fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         fmi3String v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; v[k] = m->s[vr[k]] ? m->s[vr[k]] : ""; }
    return fmi3OK;
}
fmi3Status fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const fmi3String v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; set_str(m, vr[k], v[k]); }
    return fmi3OK;
}
fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         size_t sizes[], fmi3Binary v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    for (k = 0; k < nvr; k++) {
        if (vr[k] >= NVR) return fmi3Error;
        v[k] = m->bin[vr[k]]; sizes[k] = m->bin_len[vr[k]];
    }
    return fmi3OK;
}
fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const size_t sizes[], const fmi3Binary v[], size_t nv) {
    Inst *m = c; size_t k;
    if (nv != nvr) return fmi3Error;
    for (k = 0; k < nvr; k++) { if (vr[k] >= NVR) return fmi3Error; set_bin(m, vr[k], v[k], sizes[k]); }
    return fmi3OK;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noPrior,
                      fmi3Boolean *eventNeeded, fmi3Boolean *terminate, fmi3Boolean *early,
                      fmi3Float64 *last) {
    Inst *m = c;
    int rc;
    (void)noPrior;
    *eventNeeded = fmi3False; *terminate = fmi3False; *early = fmi3False;
    rc = model_step(m, t, h);
    if (rc == MODEL_TERMINATE) {
        *terminate = fmi3True;
        flog(m, fmi3OK, "logEvents", "the model ends the simulation at t=%g", t + h);
    } else if (rc != 0) {
        *last = t;
        flog(m, fmi3Error, "logStatusError", "step from t=%g failed", t);
        return fmi3Error;
    }
    m->time = t + h;
    m->f64[0] = m->time;
    *last = m->time;
    flog(m, fmi3OK, "logEvents", "stepped to t=%g", m->time);
    return fmi3OK;
}
