/* Ends the simulation itself: the step that reaches t_end completes and sets terminateSimulation
 * (FMI 3.0, fmi3DoStep). `count` counts the completed steps. */
#define NVR 3
#define TOKEN "{pvi-cosim-test-terminate3-1}"
#include "frame.h"

static void model_start(Inst *m) { m->i32[1] = 0; m->f64[2] = 0.35; }
static void model_calc(Inst *m) { m->f64[0] = m->time; }
static int model_step(Inst *m, double t, double h) {
    m->i32[1] += 1;
    return t + h >= m->f64[2] - 1e-9 ? MODEL_TERMINATE : 0;
}
