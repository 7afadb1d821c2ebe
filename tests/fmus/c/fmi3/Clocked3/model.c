/* Event3 with a clock in its model description: the master must refuse it (it needs event mode). */
#define NVR 5
#define TOKEN "{pvi-cosim-test-clocked3-1}"
#include "frame.h"

static void model_start(Inst *m) { m->f64[1] = 0.5; }
static void model_calc(Inst *m) {
    m->f64[0] = m->time;
    m->b[3] = m->time >= m->f64[1];
    m->f64[2] = m->b[3] ? 1.0 : 0.0;
}
static int model_step(Inst *m, double t, double h) { (void)m; (void)t; (void)h; return 0; }
