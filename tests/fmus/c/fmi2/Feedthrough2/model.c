/* Feedthrough of every FMI 2.0 type: each output equals its input (or parameter) at the last set. */
#define NVR 21
#define GUID "{pvi-cosim-test-feedthrough2-1}"
#include "frame.h"

static void model_start(Inst *m) {
    m->r[0] = 0.0; m->i[2] = 0; m->b[4] = 0; m->i[6] = 1;
    m->r[8] = 0.5; m->i[9] = 3; m->b[10] = 0; set_str(m, 11, "abc"); m->i[12] = 2;
    m->r[18] = -1.0;
}

static void model_calc(Inst *m) {
    m->r[1] = m->r[0];
    m->i[3] = m->i[2];
    m->b[5] = m->b[4];
    m->i[7] = m->i[6];
    m->r[13] = m->r[8];
    m->i[14] = m->i[9];
    m->b[15] = m->b[10];
    m->i[16] = m->s[11] ? (int)strlen(m->s[11]) : 0;
    m->i[17] = m->i[12];
    m->r[20] = m->r[19];
}

static int model_step(Inst *m, double t, double h) {
    (void)h;
    /* fail_at >= 0 makes the step that starts at or after it fail (the master's error path). */
    return (m->r[18] >= 0.0 && t >= m->r[18]) ? 1 : 0;
}
