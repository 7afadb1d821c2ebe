/*
 * pvicontainer: the runtime of `pvi-cosim export-fmu` (docs/ssp.md "Closed-loop container FMU").
 *
 * One FMI 2.0 co-simulation FMU whose binary loads the case's inner FMUs (unpacked under
 * resources/<component>/) in the host's process and couples them as pvi_cosim.cosim.master does,
 * so that the container equals `pvi-cosim run` to the bit:
 *   - the inner FMUs are instantiated in component order; the container's fmi2EnterInitializationMode
 *     gives each, in the algorithm's order, setupExperiment (the host's tolerance, start and stop),
 *     the parameters the case sets or the host has set, and enterInitializationMode; its
 *     fmi2ExitInitializationMode sets the inputs the container's inputs drive (the host's values
 *     at the start time, as our master applies the signals at the start time) and exits each;
 *     then it reads every inner output, so the first step sees the initial outputs;
 *   - each internal step k runs at t_k = start + k * step (the count, not a sum of steps):
 *     `sampled` takes the components in order, each reading what the ones before it have just
 *     produced; `jacobi` sets every input from the outputs at t_k before any component steps;
 *     the container's inputs are held over the container's communication step;
 *   - a communication step must be a whole number of internal steps (variable ones are fine), up to
 *     a millionth of a step of rounding (hosts that sum their steps).
 * Every inner call is checked: a NULL instance ends instantiate with NULL, a status worse than
 * fmi2Warning ends the call with that status (fmi2Fatal as fmi2Error), each with a log line naming
 * the component, the call and the inner FMU's last message; nothing here aborts the host.
 *
 * resources/container.txt (written by pvi_cosim/io/container.py) is a list of lines of
 * space-separated fields; Reals are C99 hex floats (exact):
 *   pvi-container 1
 *   guid <the container's guid>
 *   algorithm sampled|jacobi
 *   step <hex>
 *   component <name> <modelIdentifier> <guid>        (folder resources/<name>/)
 *   order <component index>...
 *   in <component> <vr> c <source component> <source out slot> | x <container variable>
 *   out <component> <vr>
 *   var <vr> R|I|B p|i|o <set at init 0|1> <start> <component> <vr (p) or out slot (o)>...
 * Slots are numbered per component in the order of their lines.
 */
#ifdef _WIN32
#include <windows.h>
#else
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#endif
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef _WIN32
#define PLATFORM "win64"
#define LIB_EXT ".dll"
#else
#define PLATFORM "linux64"
#define LIB_EXT ".so"
#endif

#define INNER_FUNCTIONS(X)                                                                                 \
    X(fmi2Instantiate) X(fmi2FreeInstance) X(fmi2SetDebugLogging) X(fmi2SetupExperiment)                   \
    X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset)             \
    X(fmi2SetReal) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) \
    X(fmi2DoStep)

typedef struct {
    char *name, *id, *guid;
    void *lib;
    fmi2Component c;
#define MEMBER(f) f##TYPE *f;
    INNER_FUNCTIONS(MEMBER)
#undef MEMBER
    int fatal; /* it reported fmi2Fatal: never called again, not even freed (see inner_status) */
    int n_in, n_out;
    fmi2ValueReference *in_vr, *out_vr;
    fmi2Real *in_val, *out_val;
    char *in_kind;   /* 'c' connection, 'x' container input */
    int *in_a, *in_b; /* c: source component, its out slot; x: container variable, unused */
} Inner;

typedef struct {
    fmi2ValueReference vr;
    char type, kind; /* R I B; p i o */
    int apply, apply0;
    double r, r0; /* Real value and start */
    int i, i0;    /* Integer / Boolean value and start */
    int n;
    int *comp, *ref; /* targets: component and vr (p) or out slot (o) */
} Var;

enum { INSTANTIATED, INITIALIZING, STEPPING, TERMINATED, BROKEN };

typedef struct {
    char *name;
    const fmi2CallbackFunctions *host;
    fmi2CallbackFunctions inner_cb;
    int logging_on, state, jacobi;
    double step, start, stop, tolerance;
    int stop_defined, tolerance_defined;
    long long k; /* internal steps taken */
    int n_inner, n_var;
    Inner *inner;
    int *order;
    Var *var;
    char last[2048]; /* the last message an inner FMU logged */
} Container;

/* ---- logging ---- */

static void say(Container *c, fmi2Status status, const char *fmt, ...) {
    char text[4096];
    va_list args;
    va_start(args, fmt);
    vsnprintf(text, sizeof text, fmt, args);
    va_end(args);
    if (c->host && c->host->logger)
        c->host->logger(c->host->componentEnvironment, c->name, status, status > fmi2Warning ? "logStatusError" : "logAll",
                        "%s", text);
    else if (status > fmi2Warning)
        fprintf(stderr, "pvicontainer %s: %s\n", c->name, text);
}

/* The inner FMUs log through here: the message is kept for the container's own error line and passed
 * on to the host under the container's name, prefixed with the component's. The inner FMUs always
 * log (pythonfmu's layers say nothing at all otherwise, not even why instantiate failed); what
 * reaches the host is filtered here: everything when its logging is on, else warnings and worse. */
static void inner_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                         fmi2String message, ...) {
    Container *c = env;
    char text[2048];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    if (status > fmi2OK) snprintf(c->last, sizeof c->last, "%s", text);
    if (c->host && c->host->logger && (c->logging_on || status > fmi2OK))
        c->host->logger(c->host->componentEnvironment, c->name, status, category, "%s: %s", instance ? instance : "?",
                        text);
}

static const char *status_name(fmi2Status s) {
    static const char *const names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"};
    return (unsigned)s < 6 ? names[s] : "an unknown status";
}

/* An inner call's status, logged with the inner FMU's last message when it is worse than a warning.
 * An inner fmi2Fatal becomes the container's fmi2Error: the container can still be freed, and the
 * FMU that failed is left alone (the standard allows no call after fmi2Fatal, and pythonfmu's
 * fmi2FreeInstance after one crashed the process now and then; our master abandons it the same way). */
static fmi2Status inner_status(Container *c, Inner *in, const char *call, fmi2Status s) {
    if (s > fmi2Warning) {
        say(c, s > fmi2Error ? fmi2Error : s, "%s: %s returned %s%s%s", in->name, call, status_name(s),
            c->last[0] ? ": " : "", c->last);
        c->last[0] = '\0';
        if (s > fmi2Discard) c->state = BROKEN;
        if (s > fmi2Error) {
            in->fatal = 1;
            s = fmi2Error;
        }
    }
    return s;
}

#define INNER(in, call, name) do { fmi2Status s_ = inner_status(c, in, name, call); if (s_ > fmi2Warning) return s_; } while (0)

/* ---- the configuration ---- */

static char *dup_str(const char *s) {
    size_t n = strlen(s) + 1;
    char *out = malloc(n);
    if (out) memcpy(out, s, n);
    return out;
}

/* file:///C:/x, file:/x, file:///x or a plain path -> a path, %XX decoded */
static char *uri_to_path(const char *uri) {
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    }
#ifdef _WIN32
    if (p[0] == '/' && p[1] && p[2] == ':') p++; /* /C:/... */
#endif
    char *out = malloc(strlen(p) + 1), *o = out;
    if (!out) return NULL;
    for (; *p; p++) {
        unsigned hex;
        if (*p == '%' && sscanf(p + 1, "%2x", &hex) == 1) {
            *o++ = (char)hex;
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    *o = '\0';
    size_t n = strlen(out);
    while (n > 1 && (out[n - 1] == '/' || out[n - 1] == '\\')) out[--n] = '\0';
    return out;
}

/* The path as a file URI: RFC 3986 unreserved characters and '/' kept, the rest %XX. */
static char *path_to_uri(const char *path) {
    char *out = malloc(strlen(path) * 3 + 16), *o = out;
    if (!out) return NULL;
    o += sprintf(o, "file://");
#ifdef _WIN32
    *o++ = '/';
#endif
    for (const unsigned char *p = (const unsigned char *)path; *p; p++) {
        if ((*p >= 'A' && *p <= 'Z') || (*p >= 'a' && *p <= 'z') || (*p >= '0' && *p <= '9') || strchr("-._~/:", *p))
            *o++ = (char)*p;
        else if (*p == '\\')
            *o++ = '/';
        else
            o += sprintf(o, "%%%02X", *p);
    }
    *o = '\0';
    return out;
}

/* Splits `line` in place at blanks (no strtok: two containers may be instantiated on two threads). */
static int fields(char *line, char **f, int max) {
    int n = 0;
    char *p = line;
    while (n < max) {
        while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') p++;
        if (!*p) break;
        f[n++] = p;
        while (*p && *p != ' ' && *p != '\t' && *p != '\r' && *p != '\n') p++;
        if (*p) *p++ = '\0';
    }
    return n;
}

static int bad_config(Container *c, const char *path, int line, const char *what) {
    say(c, fmi2Error, "%s, line %d: %s (the container FMU is damaged; export it again)", path, line, what);
    return 0;
}

/* Two passes over the file: count, then fill. */
static int read_config(Container *c, const char *res, const char *guid) {
    char path[4096], line[8192], *f[1024];
    snprintf(path, sizeof path, "%s/container.txt", res);
    for (int pass = 0; pass < 2; pass++) {
        FILE *fh = fopen(path, "r");
        if (!fh) {
            say(c, fmi2Error, "cannot open %s", path);
            return 0;
        }
        int lineno = 0, ni = 0, nv = 0;
        int *n_in = pass ? calloc((size_t)c->n_inner + 1, sizeof *n_in) : NULL;
        int *n_out = pass ? calloc((size_t)c->n_inner + 1, sizeof *n_out) : NULL;
        while (fgets(line, sizeof line, fh)) {
            lineno++;
            int n = fields(line, f, 1024);
            if (n == 0) continue;
            if (lineno == 1 && (n != 2 || strcmp(f[0], "pvi-container") || strcmp(f[1], "1"))) {
                fclose(fh);
                return bad_config(c, path, lineno, "not a pvi-container 1 file");
            }
            if (!strcmp(f[0], "component") && n == 4) {
                if (pass) {
                    c->inner[ni].name = dup_str(f[1]);
                    c->inner[ni].id = dup_str(f[2]);
                    c->inner[ni].guid = dup_str(f[3]);
                }
                ni++;
            } else if (!strcmp(f[0], "var") && n >= 6) {
                if (pass) {
                    Var *v = &c->var[nv];
                    v->vr = (fmi2ValueReference)strtoul(f[1], NULL, 10);
                    v->type = f[2][0];
                    v->kind = f[3][0];
                    v->apply = v->apply0 = atoi(f[4]);
                    v->r = v->r0 = v->type == 'R' ? strtod(f[5], NULL) : 0.0;
                    v->i = v->i0 = v->type == 'R' ? 0 : atoi(f[5]);
                    v->n = (n - 6) / 2;
                    v->comp = calloc((size_t)v->n + 1, sizeof *v->comp);
                    v->ref = calloc((size_t)v->n + 1, sizeof *v->ref);
                    for (int k = 0; k < v->n; k++) {
                        v->comp[k] = atoi(f[6 + 2 * k]);
                        v->ref[k] = atoi(f[7 + 2 * k]);
                        if (v->comp[k] < 0 || v->comp[k] >= c->n_inner) {
                            fclose(fh);
                            return bad_config(c, path, lineno, "component index out of range");
                        }
                    }
                }
                nv++;
            } else if (pass && !strcmp(f[0], "guid") && n == 2) {
                if (guid && strcmp(guid, f[1]) != 0) {
                    say(c, fmi2Error, "fmi2Instantiate: GUID %s is not this container's %s", guid, f[1]);
                    fclose(fh);
                    return 0;
                }
            } else if (pass && !strcmp(f[0], "algorithm") && n == 2) {
                c->jacobi = !strcmp(f[1], "jacobi");
            } else if (pass && !strcmp(f[0], "step") && n == 2) {
                c->step = strtod(f[1], NULL);
            } else if (pass && !strcmp(f[0], "order") && n == c->n_inner + 1) {
                for (int k = 0; k < c->n_inner; k++) c->order[k] = atoi(f[1 + k]);
            } else if (pass && (!strcmp(f[0], "in") || !strcmp(f[0], "out"))) {
                int comp = n > 2 ? atoi(f[1]) : -1;
                if (comp < 0 || comp >= c->n_inner) {
                    fclose(fh);
                    return bad_config(c, path, lineno, "component index out of range");
                }
                if (f[0][0] == 'i') n_in[comp]++;
                else n_out[comp]++;
            }
        }
        fclose(fh);
        if (!pass) {
            c->n_inner = ni;
            c->n_var = nv;
            c->inner = calloc((size_t)ni + 1, sizeof *c->inner);
            c->order = calloc((size_t)ni + 1, sizeof *c->order);
            c->var = calloc((size_t)nv + 1, sizeof *c->var);
            if (!c->inner || !c->order || !c->var) return bad_config(c, path, 0, "out of memory");
            for (int k = 0; k < ni; k++) c->order[k] = k;
        } else {
            for (int k = 0; k < c->n_inner; k++) {
                Inner *in = &c->inner[k];
                in->in_vr = calloc((size_t)n_in[k] + 1, sizeof *in->in_vr);
                in->in_val = calloc((size_t)n_in[k] + 1, sizeof *in->in_val);
                in->in_kind = calloc((size_t)n_in[k] + 1, 1);
                in->in_a = calloc((size_t)n_in[k] + 1, sizeof *in->in_a);
                in->in_b = calloc((size_t)n_in[k] + 1, sizeof *in->in_b);
                in->out_vr = calloc((size_t)n_out[k] + 1, sizeof *in->out_vr);
                in->out_val = calloc((size_t)n_out[k] + 1, sizeof *in->out_val);
            }
            free(n_in);
            free(n_out);
        }
    }
    /* third pass: the slots, now that they have room */
    FILE *fh = fopen(path, "r");
    if (!fh) return 0;
    int lineno = 0;
    while (fgets(line, sizeof line, fh)) {
        lineno++;
        int n = fields(line, f, 1024);
        if (n >= 3 && !strcmp(f[0], "out")) {
            Inner *in = &c->inner[atoi(f[1])];
            in->out_vr[in->n_out++] = (fmi2ValueReference)strtoul(f[2], NULL, 10);
        } else if (n >= 5 && !strcmp(f[0], "in")) {
            Inner *in = &c->inner[atoi(f[1])];
            int s = in->n_in++;
            in->in_vr[s] = (fmi2ValueReference)strtoul(f[2], NULL, 10);
            in->in_kind[s] = f[3][0];
            in->in_a[s] = atoi(f[4]);
            in->in_b[s] = n > 5 ? atoi(f[5]) : 0;
            int ok = in->in_kind[s] == 'c' ? in->in_a[s] >= 0 && in->in_a[s] < c->n_inner
                                           : in->in_kind[s] == 'x' && in->in_a[s] >= 0 && in->in_a[s] < c->n_var;
            if (!ok) {
                fclose(fh);
                return bad_config(c, path, lineno, "input source out of range");
            }
        }
    }
    fclose(fh);
    for (int v = 0; v < c->n_var; v++)
        for (int t = 0; c->var[v].kind == 'o' && t < c->var[v].n; t++)
            if (c->var[v].ref[t] < 0 || c->var[v].ref[t] >= c->inner[c->var[v].comp[t]].n_out)
                return bad_config(c, path, 0, "output slot out of range");
    for (int k = 0; k < c->n_inner; k++)
        for (int s = 0; s < c->inner[k].n_in; s++)
            if (c->inner[k].in_kind[s] == 'c' && c->inner[k].in_b[s] >= c->inner[c->inner[k].in_a[s]].n_out)
                return bad_config(c, path, 0, "connection source slot out of range");
    if (!(c->step > 0.0)) return bad_config(c, path, 0, "no positive step");
    return 1;
}

/* ---- the inner FMUs ---- */

static void *load_symbol(void *lib, const char *name) {
#ifdef _WIN32
    return (void *)GetProcAddress((HMODULE)lib, name);
#else
    return dlsym(lib, name);
#endif
}

static int load_inner(Container *c, Inner *in, const char *res, fmi2Boolean visible) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s/binaries/" PLATFORM "/%s" LIB_EXT, res, in->name, in->id);
#ifdef _WIN32
    in->lib = (void *)LoadLibraryA(path);
    if (!in->lib) {
        say(c, fmi2Error, "%s: cannot load %s (Windows error %lu)", in->name, path, (unsigned long)GetLastError());
        return 0;
    }
#else
    in->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!in->lib) {
        say(c, fmi2Error, "%s: cannot load %s: %s", in->name, path, dlerror());
        return 0;
    }
#endif
#define RESOLVE(f)                                                                      \
    if (!(in->f = (f##TYPE *)load_symbol(in->lib, #f))) {                               \
        say(c, fmi2Error, "%s: %s has no function %s", in->name, path, #f);            \
        return 0;                                                                       \
    }
    INNER_FUNCTIONS(RESOLVE)
#undef RESOLVE
    snprintf(path, sizeof path, "%s/%s/resources", res, in->name);
    char *uri = path_to_uri(path);
    if (!uri) return 0;
    c->last[0] = '\0';
    in->c = in->fmi2Instantiate(in->name, fmi2CoSimulation, in->guid, uri, &c->inner_cb, visible, fmi2True);
    free(uri);
    if (!in->c) {
        say(c, fmi2Error, "%s: fmi2Instantiate returned NULL%s%s", in->name, c->last[0] ? ": " : "", c->last);
        return 0;
    }
    return 1;
}

static void free_container(Container *c) {
    if (!c) return;
    for (int k = 0; c->inner && k < c->n_inner; k++) {
        Inner *in = &c->inner[k];
        if (!in->fatal) {
            if (in->c && in->fmi2FreeInstance) in->fmi2FreeInstance(in->c);
#ifdef _WIN32
            if (in->lib) FreeLibrary((HMODULE)in->lib);
#else
            if (in->lib) dlclose(in->lib);
#endif
        }
        free(in->name), free(in->id), free(in->guid);
        free(in->in_vr), free(in->in_val), free(in->in_kind), free(in->in_a), free(in->in_b);
        free(in->out_vr), free(in->out_val);
    }
    for (int k = 0; c->var && k < c->n_var; k++) free(c->var[k].comp), free(c->var[k].ref);
    free(c->inner), free(c->order), free(c->var), free(c->name);
    free(c);
}

/* ---- FMI 2.0 ---- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Container *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->name = dup_str(instanceName ? instanceName : "container");
    c->host = functions;
    c->logging_on = loggingOn;
    fmi2CallbackFunctions cb = {inner_logger,
                                functions && functions->allocateMemory ? functions->allocateMemory : calloc,
                                functions && functions->freeMemory ? functions->freeMemory : free, NULL, c};
    memcpy((void *)&c->inner_cb, &cb, sizeof cb);
    if (fmuType != fmi2CoSimulation) {
        say(c, fmi2Error, "fmi2Instantiate: this FMU is for co-simulation only");
        free_container(c);
        return NULL;
    }
    char *res = uri_to_path(fmuResourceLocation ? fmuResourceLocation : "");
    int ok = res && c->name && read_config(c, res, fmuGUID);
    for (int k = 0; ok && k < c->n_inner; k++) ok = load_inner(c, &c->inner[k], res, visible);
    free(res);
    if (!ok) {
        free_container(c);
        return NULL;
    }
    c->state = INSTANTIATED;
    return c;
}

void fmi2FreeInstance(fmi2Component comp) { free_container(comp); }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t n, const fmi2String categories[]) {
    Container *c = comp;
    c->logging_on = loggingOn;
    /* Off: the inner FMUs keep logging and inner_logger filters. On: they get the host's categories. */
    for (int k = 0; loggingOn && k < c->n_inner; k++) {
        Inner *in = &c->inner[k];
        if (in->fatal) continue;
        INNER(in, in->fmi2SetDebugLogging(in->c, fmi2True, n, categories), "fmi2SetDebugLogging");
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Container *c = comp;
    if (c->state != INSTANTIATED) {
        say(c, fmi2Error, "fmi2SetupExperiment: only before initialization");
        return fmi2Error;
    }
    c->tolerance_defined = toleranceDefined, c->tolerance = tolerance;
    c->start = startTime;
    c->stop_defined = stopTimeDefined, c->stop = stopTime;
    return fmi2OK;
}

/* The parameters of `in` to be set (the case's, the host's), one call per type. */
static fmi2Status apply_parameters(Container *c, int index) {
    Inner *in = &c->inner[index];
    for (int pass = 0; pass < 3; pass++) {
        char type = "RIB"[pass];
        for (int v = 0; v < c->n_var; v++) {
            Var *x = &c->var[v];
            if (x->kind != 'p' || x->type != type || !x->apply) continue;
            for (int t = 0; t < x->n; t++) {
                if (x->comp[t] != index) continue;
                fmi2ValueReference vr = (fmi2ValueReference)x->ref[t];
                if (type == 'R') INNER(in, in->fmi2SetReal(in->c, &vr, 1, &x->r), "fmi2SetReal");
                else if (type == 'I') INNER(in, in->fmi2SetInteger(in->c, &vr, 1, &x->i), "fmi2SetInteger");
                else INNER(in, in->fmi2SetBoolean(in->c, &vr, 1, &x->i), "fmi2SetBoolean");
            }
        }
    }
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Container *c = comp;
    if (c->state != INSTANTIATED) {
        say(c, fmi2Error, "fmi2EnterInitializationMode: not after instantiation");
        return fmi2Error;
    }
    for (int k = 0; k < c->n_inner; k++) {
        int i = c->order[k];
        Inner *in = &c->inner[i];
        INNER(in, in->fmi2SetupExperiment(in->c, c->tolerance_defined, c->tolerance, c->start, c->stop_defined, c->stop),
              "fmi2SetupExperiment");
        fmi2Status s = apply_parameters(c, i);
        if (s > fmi2Warning) return s;
        INNER(in, in->fmi2EnterInitializationMode(in->c), "fmi2EnterInitializationMode");
    }
    c->state = INITIALIZING;
    return fmi2OK;
}

static fmi2Status get_outputs(Container *c, Inner *in) {
    if (in->n_out) INNER(in, in->fmi2GetReal(in->c, in->out_vr, (size_t)in->n_out, in->out_val), "fmi2GetReal");
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Container *c = comp;
    if (c->state != INITIALIZING) {
        say(c, fmi2Error, "fmi2ExitInitializationMode: not in initialization mode");
        return fmi2Error;
    }
    for (int k = 0; k < c->n_inner; k++) {
        Inner *in = &c->inner[c->order[k]];
        for (int s = 0; s < in->n_in; s++) {
            if (in->in_kind[s] != 'x') continue;
            INNER(in, in->fmi2SetReal(in->c, &in->in_vr[s], 1, &c->var[in->in_a[s]].r), "fmi2SetReal");
        }
        INNER(in, in->fmi2ExitInitializationMode(in->c), "fmi2ExitInitializationMode");
    }
    for (int k = 0; k < c->n_inner; k++) {
        fmi2Status s = get_outputs(c, &c->inner[c->order[k]]);
        if (s > fmi2Warning) return s;
    }
    c->k = 0;
    c->state = STEPPING;
    return fmi2OK;
}

static void gather_inputs(Container *c, Inner *in) {
    for (int s = 0; s < in->n_in; s++)
        in->in_val[s] = in->in_kind[s] == 'c' ? c->inner[in->in_a[s]].out_val[in->in_b[s]] : c->var[in->in_a[s]].r;
}

static fmi2Status set_and_step(Container *c, Inner *in, double t) {
    char call[96];
    if (in->n_in) INNER(in, in->fmi2SetReal(in->c, in->in_vr, (size_t)in->n_in, in->in_val), "fmi2SetReal");
    snprintf(call, sizeof call, "fmi2DoStep(%.9g, %.9g)", t, c->step);
    INNER(in, in->fmi2DoStep(in->c, t, c->step, fmi2True), call);
    return fmi2OK;
}

/* One internal step from t_k = start + k * step, as pvi_cosim.cosim.loop takes it. */
static fmi2Status internal_step(Container *c) {
    double t = c->start + (double)c->k * c->step;
    fmi2Status s;
    if (c->jacobi) {
        for (int k = 0; k < c->n_inner; k++) gather_inputs(c, &c->inner[c->order[k]]);
        for (int k = 0; k < c->n_inner; k++)
            if ((s = set_and_step(c, &c->inner[c->order[k]], t)) > fmi2Warning) return s;
        for (int k = 0; k < c->n_inner; k++)
            if ((s = get_outputs(c, &c->inner[c->order[k]])) > fmi2Warning) return s;
    } else {
        for (int k = 0; k < c->n_inner; k++) {
            Inner *in = &c->inner[c->order[k]];
            gather_inputs(c, in);
            if ((s = set_and_step(c, in, t)) > fmi2Warning || (s = get_outputs(c, in)) > fmi2Warning) return s;
        }
    }
    c->k++;
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Container *c = comp;
    if (c->state != STEPPING) {
        say(c, fmi2Error, "fmi2DoStep: not after initialization (or after an error)");
        return fmi2Error;
    }
    double now = c->start + (double)c->k * c->step;
    double n = floor(h / c->step + 0.5);
    /* Hosts that sum their steps drift by ulps (fmpy: 1e-13 after 2000 steps); a real mismatch is a step. */
    if (fabs(t - now) > 1e-6 * c->step) {
        say(c, fmi2Error, "fmi2DoStep(%.17g, %.17g): the container is at t = %.17g", t, h, now);
        return fmi2Error;
    }
    /* n = 0 with h within that rounding: the last "step" of a host whose summed clock ended a few ulps
     * short of the stop time (OMSimulator asks for 1.1e-13 s at 1.9999999999998905); nothing to do. */
    if (n < 0.0 || fabs(n * c->step - h) > 1e-6 * c->step) {
        say(c, fmi2Error, "fmi2DoStep(%.17g, %.17g): the communication step must be a whole number of the "
                          "container's steps of %.17g s", t, h, c->step);
        return fmi2Error;
    }
    for (long long j = 0; j < (long long)n; j++) {
        fmi2Status s = internal_step(c);
        if (s > fmi2Warning) return s;
    }
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    Container *c = comp;
    fmi2Status worst = fmi2OK;
    for (int k = 0; k < c->n_inner; k++) {
        Inner *in = &c->inner[k];
        if (in->fatal) continue;
        fmi2Status s = inner_status(c, in, "fmi2Terminate", in->fmi2Terminate(in->c));
        if (s > worst) worst = s;
    }
    c->state = TERMINATED;
    return worst;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Container *c = comp;
    for (int k = 0; k < c->n_inner; k++)
        if (c->inner[k].fatal) {
            say(c, fmi2Error, "fmi2Reset: %s reported fmi2Fatal; free this instance and instantiate a new one",
                c->inner[k].name);
            return fmi2Error;
        }
    for (int k = 0; k < c->n_inner; k++) {
        Inner *in = &c->inner[k];
        INNER(in, in->fmi2Reset(in->c), "fmi2Reset");
    }
    for (int v = 0; v < c->n_var; v++) {
        Var *x = &c->var[v];
        x->r = x->r0, x->i = x->i0, x->apply = x->apply0;
    }
    c->k = 0;
    c->state = INSTANTIATED;
    return fmi2OK;
}

static Var *find_var(Container *c, fmi2ValueReference vr, char type, const char *call) {
    for (int v = 0; v < c->n_var; v++)
        if (c->var[v].vr == vr && c->var[v].type == type) return &c->var[v];
    say(c, fmi2Error, "%s: no such variable (value reference %u)", call, (unsigned)vr);
    return NULL;
}

/* A parameter set after fmi2EnterInitializationMode goes to the inner FMUs at once. */
static fmi2Status pass_parameter(Container *c, Var *x) {
    if (c->state == INSTANTIATED) return fmi2OK;
    for (int t = 0; t < x->n; t++) {
        Inner *in = &c->inner[x->comp[t]];
        fmi2ValueReference vr = (fmi2ValueReference)x->ref[t];
        if (x->type == 'R') INNER(in, in->fmi2SetReal(in->c, &vr, 1, &x->r), "fmi2SetReal");
        else if (x->type == 'I') INNER(in, in->fmi2SetInteger(in->c, &vr, 1, &x->i), "fmi2SetInteger");
        else INNER(in, in->fmi2SetBoolean(in->c, &vr, 1, &x->i), "fmi2SetBoolean");
    }
    return fmi2OK;
}

static fmi2Status set_values(Container *c, const fmi2ValueReference vr[], size_t n, char type, const double *r,
                             const int *i, const char *call) {
    if (c->state == BROKEN || c->state == TERMINATED) {
        say(c, fmi2Error, "%s: not after an error or fmi2Terminate", call);
        return fmi2Error;
    }
    for (size_t k = 0; k < n; k++) {
        Var *x = find_var(c, vr[k], type, call);
        if (!x) return fmi2Error;
        if (x->kind == 'o') {
            say(c, fmi2Error, "%s: value reference %u is an output", call, (unsigned)vr[k]);
            return fmi2Error;
        }
        if (type == 'R') x->r = r[k];
        else x->i = type == 'B' ? (i[k] != 0) : i[k];
        if (x->kind == 'p') {
            x->apply = 1;
            fmi2Status s = pass_parameter(c, x);
            if (s > fmi2Warning) return s;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Real value[]) {
    return set_values(comp, vr, n, 'R', value, NULL, "fmi2SetReal");
}

fmi2Status fmi2SetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Integer value[]) {
    return set_values(comp, vr, n, 'I', NULL, value, "fmi2SetInteger");
}

fmi2Status fmi2SetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2Boolean value[]) {
    return set_values(comp, vr, n, 'B', NULL, value, "fmi2SetBoolean");
}

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Container *c = comp;
    for (size_t k = 0; k < n; k++) {
        Var *x = find_var(c, vr[k], 'R', "fmi2GetReal");
        if (!x) return fmi2Error;
        if (x->kind != 'o' || c->state == INSTANTIATED) {
            value[k] = x->r;
            continue;
        }
        Inner *in = &c->inner[x->comp[0]];
        if (c->state == INITIALIZING) /* not read yet: ask the FMU, as in its initialization mode */
            INNER(in, in->fmi2GetReal(in->c, &in->out_vr[x->ref[0]], 1, &value[k]), "fmi2GetReal");
        else
            value[k] = in->out_val[x->ref[0]];
    }
    return fmi2OK;
}

static fmi2Status get_ints(Container *c, const fmi2ValueReference vr[], size_t n, int value[], char type,
                           const char *call) {
    for (size_t k = 0; k < n; k++) {
        Var *x = find_var(c, vr[k], type, call);
        if (!x) return fmi2Error;
        value[k] = x->i;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Integer value[]) {
    return get_ints(comp, vr, n, value, 'I', "fmi2GetInteger");
}

fmi2Status fmi2GetBoolean(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2Boolean value[]) {
    return get_ints(comp, vr, n, value, 'B', "fmi2GetBoolean");
}

static fmi2Status unsupported(fmi2Component comp, const char *call) {
    say(comp, fmi2Error, "%s is not supported by this FMU", call);
    return fmi2Error;
}

fmi2Status fmi2GetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, fmi2String value[]) {
    (void)vr, (void)value;
    return n ? unsupported(comp, "fmi2GetString (it has no String variables)") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component comp, const fmi2ValueReference vr[], size_t n, const fmi2String value[]) {
    (void)vr, (void)value;
    return n ? unsupported(comp, "fmi2SetString (it has no String variables)") : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    (void)state;
    return unsupported(comp, "fmi2GetFMUstate");
}

fmi2Status fmi2SetFMUstate(fmi2Component comp, fmi2FMUstate state) {
    (void)state;
    return unsupported(comp, "fmi2SetFMUstate");
}

fmi2Status fmi2FreeFMUstate(fmi2Component comp, fmi2FMUstate *state) {
    (void)state;
    return unsupported(comp, "fmi2FreeFMUstate");
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component comp, fmi2FMUstate state, size_t *size) {
    (void)state, (void)size;
    return unsupported(comp, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component comp, fmi2FMUstate state, fmi2Byte bytes[], size_t size) {
    (void)state, (void)bytes, (void)size;
    return unsupported(comp, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component comp, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state) {
    (void)bytes, (void)size, (void)state;
    return unsupported(comp, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component comp, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]) {
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return unsupported(comp, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    return unsupported(comp, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component comp, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)n, (void)order, (void)value;
    return unsupported(comp, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2CancelStep(fmi2Component comp) { return unsupported(comp, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    (void)s, (void)value;
    return unsupported(comp, "fmi2GetStatus");
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Container *c = comp;
    if (s == fmi2LastSuccessfulTime) {
        *value = c->start + (double)c->k * c->step;
        return fmi2OK;
    }
    return unsupported(comp, "fmi2GetRealStatus (other than fmi2LastSuccessfulTime)");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s, (void)value;
    return unsupported(comp, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    (void)s, (void)value;
    return unsupported(comp, "fmi2GetBooleanStatus");
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)s, (void)value;
    return unsupported(comp, "fmi2GetStringStatus");
}

/* Model-exchange functions a CS-only FMU still exports in some hosts' eyes: none are needed here. */
