/* A time event: y switches from 0 to 1 (and `fired` to true) at t_event. */
#define NVR 3
#define GUID "{pvi-cosim-test-event2-1}"
#include "frame.h"

static void model_start(Inst *m) { m->r[0] = 0.5; }
static void model_calc(Inst *m) {
    m->b[2] = m->time >= m->r[0];
    m->r[1] = m->b[2] ? 1.0 : 0.0;
}
static int model_step(Inst *m, double t, double h) { (void)m; (void)t; (void)h; return 0; }
