/* A counter: the Int32 output grows by `increment` at every step. */
#define NVR 3
#define TOKEN "{pvi-cosim-test-counter3-1}"
#include "frame.h"

static void model_start(Inst *m) { m->i32[1] = 0; m->i32[2] = 1; }
static void model_calc(Inst *m) { m->f64[0] = m->time; }
static int model_step(Inst *m, double t, double h) {
    (void)t; (void)h;
    m->i32[1] += m->i32[2];
    return 0;
}
