/*
 * PviSignalSource: replays precomputed disturbance signals (F_d, x_base, v_base, a_base) from
 * resources/signals.csv, so that an SSP archive carries its experiment and needs no system inputs.
 *
 * The file: one header line, then rows "time,F_d,x_base,v_base,a_base" (numbers as strtod reads
 * them; pvi-cosim writes 17 significant digits, which round-trip exactly). The `table` semantics:
 * linear interpolation between rows; a repeated time stamp is a discontinuity (the left value before
 * it, the right value from that instant on); before the first and after the last row the end values
 * hold. A time within 1e-9 of the mean row spacing of a row is that row's time: hosts that sum their
 * steps (fmpy adds h 2000 times: 1e-13 off) still read the sample itself, not a blend.
 *
 * The outputs at communication point t are the signals at t: after fmi2DoStep(t, h), at t + h.
 * Self-contained on purpose (not fmi2_common.h): the table lives outside the copied FMU state.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "PviSignalSource_vars.h" /* generated: MODEL_NAME, MODEL_GUID, value references */
#include "fmi2Functions.h"

#define N_SIGNALS 4 /* R_F_d .. R_a_base, value references 0..3 */
#define STATE_MAGIC 0x50564953u /* "PVIS" */

enum { PHASE_INSTANTIATED, PHASE_INIT, PHASE_STEP, PHASE_TERMINATED };

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    int logging;
    int phase;
    double t;      /* the current communication point */
    size_t n;      /* rows */
    double *time;  /* n time stamps */
    double *y;     /* N_SIGNALS * n values, signal-major */
    double tol;    /* a time this close to a row's is that row's */
} Instance;

typedef struct {
    unsigned magic;
    double t;
} State;

static void log_msg(Instance *c, fmi2Status status, const char *fmt, ...) {
    if (!c->cb.logger || (status == fmi2OK && !c->logging)) return;
    char text[1024];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    c->cb.logger(c->cb.componentEnvironment, c->name, status, status >= fmi2Error ? "logStatusError" : "logStatusWarning",
                 "%s", text);
}

/* ---- the table ---- */

/* The file path of a file: URI (file:///p, file:/p, file://localhost/p), percent-decoded. */
static char *uri_to_path(const char *uri, const char *leaf) {
    if (!uri || strncmp(uri, "file:", 5) != 0) return NULL;
    const char *p = uri + 5;
    if (strncmp(p, "//", 2) == 0) {
        p += 2;
        p = strchr(p, '/'); /* skip the authority (empty or localhost) */
        if (!p) return NULL;
    }
    if (p[0] == '/' && p[1] && p[2] == ':') p++; /* /C:/... on Windows */
    char *out = (char *)malloc(strlen(p) + strlen(leaf) + 2);
    if (!out) return NULL;
    char *o = out;
    for (; *p; p++) {
        if (*p == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            *o++ = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    if (o > out && o[-1] == '/') o--;
    *o++ = '/';
    strcpy(o, leaf);
    return out;
}

static char *read_file(const char *path, long *size) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    char *text = NULL;
    if (fseek(f, 0, SEEK_END) == 0 && (*size = ftell(f)) >= 0 && fseek(f, 0, SEEK_SET) == 0) {
        text = (char *)malloc((size_t)*size + 1);
        if (text && fread(text, 1, (size_t)*size, f) != (size_t)*size) {
            free(text);
            text = NULL;
        }
        if (text) text[*size] = 0;
    }
    fclose(f);
    return text;
}

/* Parse the rows after the header; 0 on success, else logs the row and returns -1. */
static int parse_table(Instance *c, const char *path, char *text) {
    size_t rows = 0;
    for (const char *q = text; *q; q++) rows += *q == '\n';
    char *line = strchr(text, '\n'); /* skip the header */
    if (!line) goto empty;
    c->time = (double *)malloc(sizeof(double) * (rows + 1));
    c->y = (double *)malloc(sizeof(double) * N_SIGNALS * (rows + 1));
    if (!c->time || !c->y) return -1;
    size_t n = 0;
    for (char *p = line + 1; *p;) {
        while (*p == '\r' || *p == '\n') p++;
        if (!*p) break;
        double v[1 + N_SIGNALS];
        for (int k = 0; k <= N_SIGNALS; k++) {
            char *end;
            v[k] = strtod(p, &end);
            if (end == p || !isfinite(v[k]) || (k < N_SIGNALS && *end != ',')) {
                log_msg(c, fmi2Error, "%s: row %lu: expected %d finite numbers separated by commas", path,
                        (unsigned long)(n + 2), 1 + N_SIGNALS);
                return -1;
            }
            p = end + (k < N_SIGNALS);
        }
        if (n > 0 && v[0] < c->time[n - 1]) {
            log_msg(c, fmi2Error, "%s: row %lu: time %.17g before the previous row's", path, (unsigned long)(n + 2),
                    v[0]);
            return -1;
        }
        c->time[n] = v[0];
        for (int k = 0; k < N_SIGNALS; k++) c->y[k * (rows + 1) + n] = v[k + 1];
        n++;
    }
    if (n == 0) goto empty;
    /* compact the signal-major blocks from stride rows + 1 to stride n */
    for (int k = 1; k < N_SIGNALS; k++) memmove(c->y + k * n, c->y + k * (rows + 1), sizeof(double) * n);
    c->n = n;
    c->tol = n > 1 ? 1e-9 * (c->time[n - 1] - c->time[0]) / (double)(n - 1) : 0.0;
    return 0;
empty:
    log_msg(c, fmi2Error, "%s: no rows after the header", path);
    return -1;
}

/* Signal k at time t with the table semantics (see the top of the file). */
static double value_at(const Instance *c, int k, double t) {
    const double *y = c->y + (size_t)k * c->n;
    if (t + c->tol < c->time[0]) return y[0];
    size_t lo = 0, hi = c->n; /* the largest i with time[i] <= t + tol, by bisection */
    while (hi - lo > 1) {
        size_t mid = lo + (hi - lo) / 2;
        if (c->time[mid] <= t + c->tol) lo = mid;
        else hi = mid;
    }
    if (lo == c->n - 1 || fabs(t - c->time[lo]) <= c->tol) return y[lo];
    double w = (t - c->time[lo]) / (c->time[lo + 1] - c->time[lo]);
    return y[lo] + w * (y[lo + 1] - y[lo]);
}

/* ---- FMI 2.0 ---- */

#define INSTANCE()                           \
    Instance *c = (Instance *)component;     \
    if (!c) return fmi2Error

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean on, size_t n, const fmi2String cats[]) {
    INSTANCE();
    (void)n, (void)cats;
    c->logging = on ? 1 : 0;
    return fmi2OK;
}

void fmi2FreeInstance(fmi2Component component) {
    Instance *c = (Instance *)component;
    if (!c) return;
    free(c->time);
    free(c->y);
    free(c->name);
    free(c);
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid, fmi2String location,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions || !instanceName) return NULL;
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
    if (fmuType != fmi2CoSimulation) {
        log_msg(c, fmi2Error, "%s is a co-simulation FMU only", MODEL_NAME);
        goto fail;
    }
    if (!guid || strcmp(guid, MODEL_GUID) != 0) {
        log_msg(c, fmi2Error, "GUID %s does not match this binary's %s", guid ? guid : "(null)", MODEL_GUID);
        goto fail;
    }
    char *path = uri_to_path(location, "signals.csv");
    if (!path) {
        log_msg(c, fmi2Error, "resource location %s is not a file: URI", location ? location : "(null)");
        goto fail;
    }
    long size = 0;
    char *text = read_file(path, &size);
    if (!text) {
        log_msg(c, fmi2Error, "cannot read %s", path);
        free(path);
        goto fail;
    }
    int bad = parse_table(c, path, text);
    free(text);
    free(path);
    if (bad) goto fail;
    c->phase = PHASE_INSTANTIATED;
    return c;
fail:
    fmi2FreeInstance(c);
    return NULL;
}

fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) {
    INSTANCE();
    (void)tolDefined, (void)tol, (void)stopDefined, (void)stop;
    c->t = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component component) {
    INSTANCE();
    c->phase = PHASE_INIT;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component component) {
    INSTANCE();
    c->phase = PHASE_STEP;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component component) {
    INSTANCE();
    c->phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component component) {
    INSTANCE();
    c->t = 0.0;
    c->phase = PHASE_INSTANTIATED;
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    INSTANCE();
    for (size_t k = 0; k < nvr; k++) {
        if (vr[k] >= N_SIGNALS) {
            log_msg(c, fmi2Error, "fmi2GetReal: no variable with value reference %u", (unsigned)vr[k]);
            return fmi2Error;
        }
        value[k] = value_at(c, (int)vr[k], c->t);
    }
    return fmi2OK;
}

static fmi2Status no_such(fmi2Component component, const char *fn, size_t nvr) {
    INSTANCE();
    if (nvr == 0) return fmi2OK;
    log_msg(c, fmi2Error, "%s: %s has only the Real outputs F_d, x_base, v_base, a_base", fn, MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer v[]) {
    (void)vr, (void)v;
    return no_such(c, "fmi2GetInteger", nvr);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean v[]) {
    (void)vr, (void)v;
    return no_such(c, "fmi2GetBoolean", nvr);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String v[]) {
    (void)vr, (void)v;
    return no_such(c, "fmi2GetString", nvr);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real v[]) {
    (void)vr, (void)v;
    return no_such(c, "fmi2SetReal (outputs cannot be set)", nvr);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer v[]) {
    (void)vr, (void)v;
    return no_such(c, "fmi2SetInteger", nvr);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean v[]) {
    (void)vr, (void)v;
    return no_such(c, "fmi2SetBoolean", nvr);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String v[]) {
    (void)vr, (void)v;
    return no_such(c, "fmi2SetString", nvr);
}

/* ---- FMU state: the current time (the table is immutable and stays with the instance) ---- */

fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate *state) {
    INSTANCE();
    State *s = *state ? (State *)*state : (State *)malloc(sizeof(State));
    if (!s) return fmi2Error;
    s->magic = STATE_MAGIC;
    s->t = c->t;
    *state = s;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate state) {
    INSTANCE();
    if (!state || ((State *)state)->magic != STATE_MAGIC) return fmi2Error;
    c->t = ((State *)state)->t;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate *state) {
    INSTANCE();
    if (state && *state) {
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate state, size_t *size) {
    INSTANCE();
    (void)state;
    *size = sizeof(State);
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    INSTANCE();
    if (!state || size < sizeof(State)) return fmi2Error;
    memcpy(bytes, state, sizeof(State));
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    INSTANCE();
    State s;
    if (size != sizeof s) goto bad;
    memcpy(&s, bytes, sizeof s);
    if (s.magic != STATE_MAGIC) goto bad;
    State *copy = (State *)malloc(sizeof s);
    if (!copy) return fmi2Error;
    *copy = s;
    *state = copy;
    return fmi2OK;
bad:
    log_msg(c, fmi2Error, "fmi2DeSerializeFMUstate: not a serialized %s state", MODEL_NAME);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component component, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[],
                                        fmi2Real dz[]) {
    INSTANCE();
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    log_msg(c, fmi2Error, "%s does not provide directional derivatives", MODEL_NAME);
    return fmi2Error;
}

/* ---- co-simulation ---- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    return no_such(c, "fmi2SetRealInputDerivatives", nvr);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)order, (void)value;
    return no_such(c, "fmi2GetRealOutputDerivatives", nvr);
}

fmi2Status fmi2DoStep(fmi2Component component, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    INSTANCE();
    (void)noSetPrior;
    if (c->phase != PHASE_STEP) {
        log_msg(c, fmi2Error, "fmi2DoStep outside step mode (call fmi2ExitInitializationMode first)");
        return fmi2Error;
    }
    c->t = t + h;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component component) {
    INSTANCE();
    log_msg(c, fmi2Error, "fmi2CancelStep: doStep never runs asynchronously");
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component component, const fmi2StatusKind s, fmi2Status *value) {
    INSTANCE();
    (void)s;
    *value = fmi2OK;
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component component, const fmi2StatusKind s, fmi2Real *value) {
    INSTANCE();
    (void)s, (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component component, const fmi2StatusKind s, fmi2Integer *value) {
    INSTANCE();
    (void)s, (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component component, const fmi2StatusKind s, fmi2Boolean *value) {
    INSTANCE();
    (void)s, (void)value;
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component component, const fmi2StatusKind s, fmi2String *value) {
    INSTANCE();
    (void)s, (void)value;
    return fmi2Discard;
}
