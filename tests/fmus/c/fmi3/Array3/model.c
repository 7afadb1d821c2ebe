/* Array outputs: y = [t, 2t, 3t] (Float64[3]), n = [k, -k] (Int32[2], k the steps taken) and z
 * (Float64[nz], its size set by the structural parameter nz = 2): z = [1, 2]. */
#define NVR 9
#define TOKEN "{pvi-cosim-test-array3-1}"
#define MODEL_SIZES {1, 3, 0, 0, 2, 0, 1, 2, 0}
#include "frame.h"

static void model_start(Inst *m) { m->u64[6] = 2; m->i32[4] = 0; }
static void model_calc(Inst *m) {
    int i;
    m->f64[0] = m->time;
    for (i = 0; i < 3; i++) m->f64[1 + i] = (i + 1) * m->time;
    m->i32[5] = -m->i32[4];
    m->f64[7] = 1.0;
    m->f64[8] = 2.0;
}
static int model_step(Inst *m, double t, double h) {
    (void)t; (void)h;
    m->i32[4] += 1;
    return 0;
}
