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
