/* Ends the simulation itself: a step from t >= t_end returns fmi2Discard, and then
 * fmi2GetBooleanStatus(fmi2Terminated) is true (FMI 2.0, section 4.2.3). `count` counts the steps. */
#define NVR 2
#define GUID "{pvi-cosim-test-terminate2-1}"
#include "frame.h"

static void model_start(Inst *m) { m->r[0] = 0.0; m->r[1] = 0.35; }
static void model_calc(Inst *m) { (void)m; }
static int model_step(Inst *m, double t, double h) {
    (void)h;
    if (t >= m->r[1] - 1e-9) return MODEL_TERMINATE;
    m->r[0] += 1.0;
    return 0;
}
