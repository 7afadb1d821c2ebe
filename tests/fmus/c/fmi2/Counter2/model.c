/* A counter: the Integer output grows by `increment` at every step. */
#define NVR 2
#define GUID "{pvi-cosim-test-counter2-1}"
#include "frame.h"

static void model_start(Inst *m) { m->i[0] = 0; m->i[1] = 1; }
static void model_calc(Inst *m) { (void)m; }
static int model_step(Inst *m, double t, double h) {
    (void)t; (void)h;
    m->i[0] += m->i[1];
    return 0;
}
