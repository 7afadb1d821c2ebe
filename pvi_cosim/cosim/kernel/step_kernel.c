/* The master's inner loop in C: a chunk of macro steps without returning to Python.
 *
 * It does exactly what pvi_cosim.cosim.loop.RealLoop does per step, in the same order, and nothing
 * else: the algorithm's schedule of actions (`ops`: set a unit's inputs — copy the connections,
 * write the signal samples —, step it, read its outputs), fmi2SetReal / fmi2DoStep / fmi2GetReal
 * through the function pointers fmpy resolved, check the statuses, record every `stride` steps,
 * check every output for finiteness and the limited outputs for their ranges, then look at the
 * Ctrl-C flag and bump the watchdog's heartbeat. It only moves doubles and calls FMI functions, so
 * a run gives the same bits as the Python loop. Anything that needs a message goes back to Python
 * (pvi_cosim/kernel/__init__.py), which raises the same exceptions as the Python loop.
 *
 * Compiled at first use (-O2 -ffp-contract=off: t = start + k*step must round as in Python).
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

typedef int (*set_real_fn)(void *c, const unsigned int *vr, size_t n, const double *v);
typedef int (*do_step_fn)(void *c, double t, double h, int no_set_prior);
typedef int (*get_real_fn)(void *c, const unsigned int *vr, size_t n, double *v);

typedef struct {
    void *component;
    set_real_fn set_real;
    do_step_fn do_step;
    get_real_fn get_real;
    const unsigned int *in_vr;
    int64_t n_in;
    double *in_values;
    const unsigned int *out_vr;
    int64_t n_out;
    double *out_values;
    int64_t copy_begin, copy_end; /* connections into this FMU: copies[copy_begin:copy_end] */
    int64_t feed_begin, feed_end; /* signals into this FMU: feeds[feed_begin:feed_end] */
    int64_t every;                /* steps at base steps k with k % every == 0 (multi-rate) */
    double h;                     /* its communication step: every * the base step */
} kfmu;

typedef struct { double *dst; const double *src; } kcopy;
typedef struct { double *dst; int64_t signal; } kfeed;
/* sample k of a signal is base[(k - k0) * stride]; stride 0 for a constant */
typedef struct { const double *base; int64_t k0; int64_t stride; } ksignal;
typedef struct { const double *values; int64_t n; } kspan;
typedef struct { const double *value; double lo, hi; } krange;
typedef struct { const double *src; int64_t n; int64_t offset; } kblock;
/* one action of the algorithm's schedule (pvi_cosim.cosim.algorithms): what, on which FMU */
typedef struct { int32_t op; int32_t fmu; } kop;

enum { K_DONE = 0, K_FMI_FAILED = 1, K_NON_FINITE = 2, K_OUT_OF_RANGE = 3, K_INTERRUPTED = 4 };
enum { CALL_SET = 0, CALL_STEP = 1, CALL_GET = 2 };
enum { OP_INPUTS = 0, OP_STEP = 1, OP_OUTPUTS = 2 };

typedef struct {
    int64_t n_fmu;
    kfmu *fmus;
    kcopy *copies;
    kfeed *feeds;
    ksignal *signals;
    int64_t n_finite;
    kspan *finite;
    int64_t n_range;
    krange *ranges;
    int64_t n_blocks;
    kblock *blocks;
    double *record;
    int64_t width;
    int64_t stride;
    double start, step;
    int64_t n_ops;
    kop *ops;                    /* one base step: the algorithm's actions in order */
    volatile int32_t *interrupt; /* set by the (deferred) Ctrl-C handler */
    volatile int64_t *beat;      /* the watchdog's heartbeat: the last completed step */
    volatile int32_t *in_step;   /* index of the FMU inside fmi2DoStep, -1 otherwise */
    volatile int64_t *rows;      /* rows recorded so far */
    int64_t k;                   /* next step */
    int64_t left;                /* steps until the next recorded row */
    int64_t fail_fmu, fail_call, fail_status;
} kplan;

static void feed(const kplan *p, const kfmu *f, int64_t k) {
    for (int64_t j = f->copy_begin; j < f->copy_end; j++)
        *p->copies[j].dst = *p->copies[j].src;
    for (int64_t j = f->feed_begin; j < f->feed_end; j++) {
        const ksignal *s = &p->signals[p->feeds[j].signal];
        *p->feeds[j].dst = s->base[(k - s->k0) * s->stride];
    }
}

static int fail(kplan *p, int64_t k, int64_t i, int64_t call, int status) {
    p->k = k;
    p->fail_fmu = i;
    p->fail_call = call;
    p->fail_status = status;
    return K_FMI_FAILED;
}

static int set_and_step(kplan *p, int64_t k, int64_t i, double t) {
    kfmu *f = &p->fmus[i];
    int status;
    if (f->n_in) {
        status = f->set_real(f->component, f->in_vr, (size_t)f->n_in, f->in_values);
        if (status > 1) return fail(p, k, i, CALL_SET, status);
    }
    *p->in_step = (int32_t)i;
    status = f->do_step(f->component, t, f->h, 1);
    *p->in_step = -1;
    if (status > 1) return fail(p, k, i, CALL_STEP, status);
    return K_DONE;
}

static int get(kplan *p, int64_t k, int64_t i) {
    kfmu *f = &p->fmus[i];
    if (f->n_out) {
        int status = f->get_real(f->component, f->out_vr, (size_t)f->n_out, f->out_values);
        if (status > 1) return fail(p, k, i, CALL_GET, status);
    }
    return K_DONE;
}

/* Steps p->k .. k_end - 1. On return p->k is the number of steps completed, except after an FMI
 * failure, where it is the failing step (which did not complete). */
int pvi_run_chunk(kplan *p, int64_t k_end) {
    int rc;
    for (int64_t k = p->k; k < k_end; k++) {
        double t = p->start + (double)k * p->step;
        /* The algorithm's schedule; a unit of a slower rate acts only at its own instants. */
        for (int64_t j = 0; j < p->n_ops; j++) {
            int64_t i = p->ops[j].fmu;
            const kfmu *f = &p->fmus[i];
            if (f->every != 1 && k % f->every != 0) continue;
            switch (p->ops[j].op) {
            case OP_INPUTS: feed(p, f, k); break;
            case OP_STEP: if ((rc = set_and_step(p, k, i, t)) != K_DONE) return rc; break;
            default: if ((rc = get(p, k, i)) != K_DONE) return rc; break;
            }
        }
        p->k = k + 1;
        /* Observers, in the order recorder, finite guard, range guard, Ctrl-C, watchdog. */
        if (--p->left == 0) {
            p->left = p->stride;
            double *row = p->record + *p->rows * p->width;
            for (int64_t b = 0; b < p->n_blocks; b++)
                memcpy(row + p->blocks[b].offset, p->blocks[b].src, (size_t)p->blocks[b].n * sizeof(double));
            *p->rows = *p->rows + 1;
        }
        for (int64_t s = 0; s < p->n_finite; s++)
            for (int64_t j = 0; j < p->finite[s].n; j++)
                if (!isfinite(p->finite[s].values[j])) return K_NON_FINITE;
        for (int64_t r = 0; r < p->n_range; r++) {
            double v = *p->ranges[r].value;
            if (!(p->ranges[r].lo <= v && v <= p->ranges[r].hi)) return K_OUT_OF_RANGE;
        }
        if (*p->interrupt) return K_INTERRUPTED;
        *p->beat = k;
    }
    return K_DONE;
}

/* sizeof(kplan), so Python can check its ctypes mirror against the compiled layout. */
int64_t pvi_plan_size(void) { return (int64_t)sizeof(kplan); }

/* ---- The typed kernel: FMI 2.0 and 3.0 units with variables of any numeric type ------------
 *
 * The twin of pvi_cosim.cosim.typed_loop.TypedLoop, as pvi_run_chunk is of the Real loop: the same
 * schedule, each unit's ports as groups of one type (one set/get call each), copies that cast
 * between numeric types exactly as the Python loop's memoryview assignments do, and typed record
 * columns. What it cannot do bit for bit (a `convert: round`, a value that does not fit its input)
 * it leaves to Python: the master then uses the typed loop, or re-raises the Python loop's error.
 */
#include <float.h>
#include <stdbool.h>

enum { T_F64, T_F32, T_I8, T_U8, T_I16, T_U16, T_I32, T_U32, T_I64, T_U64, T_BOOL };
enum { CONV_CAST = 0, CONV_SCALE = 1, CONV_REAL = 2 };
enum { K_BAD_INPUT = 5, K_TERMINATED = 6 };

typedef int (*set2_fn)(void *c, const unsigned int *vr, size_t n, const void *v);
typedef int (*set3_fn)(void *c, const unsigned int *vr, size_t n, const void *v, size_t nv);
typedef int (*step3_fn)(void *c, double t, double h, bool no_prior, bool *event, bool *terminate, bool *early,
                        double *last);

typedef struct { void *fn; const unsigned int *vr; int64_t nvr; void *values; int64_t nvalues; } tcall;
typedef struct {
    void *component;
    void *do_step;
    int64_t fmi3;
    int64_t set_begin, set_end, get_begin, get_end; /* calls[...] */
    int64_t copy_begin, copy_end, feed_begin, feed_end;
    int64_t every;
    double h;
} tfmu;
typedef struct { void *dst; const void *src; int32_t dst_type, src_type; int32_t conv, pad; double scale; } tcopy;
typedef struct { void *dst; const void *base; int64_t size; } tfeed; /* sample k at base + k * size */
typedef struct { const void *value; int64_t type; } tvalue;
typedef struct { const void *value; int64_t type; double lo, hi; } trange;
typedef struct { const void *src; int64_t src_type; void *column; int64_t column_type; } tcolumn;

typedef struct {
    int64_t n_fmu;
    tfmu *fmus;
    tcall *calls;
    tcopy *copies;
    tfeed *feeds;
    int64_t n_finite;
    tvalue *finite;
    int64_t n_range;
    trange *ranges;
    int64_t n_columns;
    tcolumn *columns;
    int64_t stride;
    double start, step;
    int64_t n_ops;
    kop *ops;
    volatile int32_t *interrupt;
    volatile int64_t *beat;
    volatile int32_t *in_step;
    volatile int64_t *rows;
    int64_t k, left;
    int64_t fail_fmu, fail_call, fail_status; /* fail_call: -1 doStep, else the index into calls */
} tplan;

static double as_double(const void *p, int t) {
    switch (t) {
    case T_F64: return *(const double *)p;
    case T_F32: return (double)*(const float *)p;
    case T_I8: return (double)*(const int8_t *)p;
    case T_U8: return (double)*(const uint8_t *)p;
    case T_I16: return (double)*(const int16_t *)p;
    case T_U16: return (double)*(const uint16_t *)p;
    case T_I32: return (double)*(const int32_t *)p;
    case T_U32: return (double)*(const uint32_t *)p;
    case T_I64: return (double)*(const int64_t *)p;
    case T_U64: return (double)*(const uint64_t *)p;
    default: return *(const bool *)p ? 1.0 : 0.0;
    }
}

static int64_t as_int(const void *p, int t) {
    switch (t) {
    case T_I8: return *(const int8_t *)p;
    case T_U8: return *(const uint8_t *)p;
    case T_I16: return *(const int16_t *)p;
    case T_U16: return *(const uint16_t *)p;
    case T_I32: return *(const int32_t *)p;
    case T_U32: return *(const uint32_t *)p;
    case T_I64: return *(const int64_t *)p;
    case T_BOOL: return *(const bool *)p ? 1 : 0;
    default: return (int64_t)*(const uint64_t *)p;
    }
}

/* Store an integer value; 0 when it does not fit (the caller leaves the error to Python). */
static int put_int(void *p, int t, int64_t v) {
    switch (t) {
    case T_I8: if (v < INT8_MIN || v > INT8_MAX) return 0; *(int8_t *)p = (int8_t)v; return 1;
    case T_U8: if (v < 0 || v > UINT8_MAX) return 0; *(uint8_t *)p = (uint8_t)v; return 1;
    case T_I16: if (v < INT16_MIN || v > INT16_MAX) return 0; *(int16_t *)p = (int16_t)v; return 1;
    case T_U16: if (v < 0 || v > UINT16_MAX) return 0; *(uint16_t *)p = (uint16_t)v; return 1;
    case T_I32: if (v < INT32_MIN || v > INT32_MAX) return 0; *(int32_t *)p = (int32_t)v; return 1;
    case T_U32: if (v < 0 || v > (int64_t)UINT32_MAX) return 0; *(uint32_t *)p = (uint32_t)v; return 1;
    case T_I64: *(int64_t *)p = v; return 1;
    case T_BOOL: *(bool *)p = v != 0; return 1;
    default: if (v < 0) return 0; *(uint64_t *)p = (uint64_t)v; return 1;
    }
}

static int copy_value(const tcopy *c) {
    if (c->conv == CONV_CAST && c->dst_type == c->src_type) {
        switch (c->dst_type) {
        case T_F64: case T_I64: case T_U64: *(int64_t *)c->dst = *(const int64_t *)c->src; return 1;
        case T_F32: case T_I32: case T_U32: *(int32_t *)c->dst = *(const int32_t *)c->src; return 1;
        case T_I16: case T_U16: *(int16_t *)c->dst = *(const int16_t *)c->src; return 1;
        default: *(int8_t *)c->dst = *(const int8_t *)c->src; return 1;
        }
    }
    if (c->dst_type == T_F64 || c->dst_type == T_F32) {
        double v = as_double(c->src, c->src_type);
        if (c->conv == CONV_SCALE) v = v * c->scale;
        if (c->dst_type == T_F64) { *(double *)c->dst = v; return 1; }
        if (isfinite(v) && (v > FLT_MAX || v < -FLT_MAX)) return 0; /* Python: OverflowError */
        *(float *)c->dst = (float)v;
        return 1;
    }
    if (c->src_type == T_U64 && c->dst_type == T_U64) { *(uint64_t *)c->dst = *(const uint64_t *)c->src; return 1; }
    if (c->src_type == T_U64 && *(const uint64_t *)c->src > (uint64_t)INT64_MAX) return 0;
    return put_int(c->dst, c->dst_type, as_int(c->src, c->src_type));
}

static void put_column(const tcolumn *c, int64_t row) {
    switch (c->column_type) {
    case T_F64: ((double *)c->column)[row] = as_double(c->src, (int)c->src_type); break;
    case T_U64: ((uint64_t *)c->column)[row] = (uint64_t)as_int(c->src, (int)c->src_type); break;
    case T_I8: ((int8_t *)c->column)[row] = (int8_t)as_int(c->src, (int)c->src_type); break;
    default: ((int64_t *)c->column)[row] = as_int(c->src, (int)c->src_type); break;
    }
}

static int tfail(tplan *p, int64_t k, int64_t i, int64_t call, int status) {
    p->k = k;
    p->fail_fmu = i;
    p->fail_call = call;
    p->fail_status = status;
    return K_FMI_FAILED;
}

static int tcalls(tplan *p, int64_t k, int64_t i, int64_t begin, int64_t end, int fmi3) {
    for (int64_t j = begin; j < end; j++) {
        const tcall *c = &p->calls[j];
        int status = fmi3 ? ((set3_fn)c->fn)(p->fmus[i].component, c->vr, (size_t)c->nvr, c->values, (size_t)c->nvalues)
                          : ((set2_fn)c->fn)(p->fmus[i].component, c->vr, (size_t)c->nvr, c->values);
        if (status > 1) return tfail(p, k, i, j, status);
    }
    return K_DONE;
}

int pvi_run_typed_chunk(tplan *p, int64_t k_end) {
    int rc;
    for (int64_t k = p->k; k < k_end; k++) {
        double t = p->start + (double)k * p->step;
        int64_t ending = -1;
        for (int64_t j = 0; j < p->n_ops; j++) {
            int64_t i = p->ops[j].fmu;
            const tfmu *f = &p->fmus[i];
            if (f->every != 1 && k % f->every != 0) continue;
            if (p->ops[j].op == OP_INPUTS) {
                for (int64_t c = f->copy_begin; c < f->copy_end; c++)
                    if (!copy_value(&p->copies[c])) { p->k = k; p->fail_fmu = i; return K_BAD_INPUT; }
                for (int64_t c = f->feed_begin; c < f->feed_end; c++)
                    memcpy(p->feeds[c].dst, (const char *)p->feeds[c].base + k * p->feeds[c].size,
                           (size_t)p->feeds[c].size);
            } else if (p->ops[j].op == OP_STEP) {
                int status;
                if ((rc = tcalls(p, k, i, f->set_begin, f->set_end, (int)f->fmi3)) != K_DONE) return rc;
                *p->in_step = (int32_t)i;
                if (f->fmi3) {
                    bool event = false, terminate = false, early = false;
                    double last = t;
                    status = ((step3_fn)f->do_step)(f->component, t, f->h, true, &event, &terminate, &early, &last);
                    if (status <= 1 && terminate && ending < 0) ending = i;
                } else {
                    status = ((do_step_fn)f->do_step)(f->component, t, f->h, 1);
                }
                *p->in_step = -1;
                if (status > 1) return tfail(p, k, i, -1, status);
            } else if ((rc = tcalls(p, k, i, f->get_begin, f->get_end, (int)f->fmi3)) != K_DONE) {
                return rc;
            }
        }
        p->k = k + 1;
        if (--p->left == 0) {
            p->left = p->stride;
            for (int64_t c = 0; c < p->n_columns; c++) put_column(&p->columns[c], *p->rows);
            *p->rows = *p->rows + 1;
        }
        for (int64_t s = 0; s < p->n_finite; s++)
            if (!isfinite(as_double(p->finite[s].value, (int)p->finite[s].type))) return K_NON_FINITE;
        for (int64_t r = 0; r < p->n_range; r++) {
            double v = as_double(p->ranges[r].value, (int)p->ranges[r].type);
            if (!(p->ranges[r].lo <= v && v <= p->ranges[r].hi)) return K_OUT_OF_RANGE;
        }
        if (ending >= 0) { p->fail_fmu = ending; return K_TERMINATED; }
        if (*p->interrupt) return K_INTERRUPTED;
        *p->beat = k;
    }
    return K_DONE;
}

int64_t pvi_typed_plan_size(void) { return (int64_t)sizeof(tplan); }
