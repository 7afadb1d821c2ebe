/* Feedthrough of every FMI 3.0 type: each output equals its input (or parameter) at the last set. */
#define NVR 33
#define TOKEN "{pvi-cosim-test-feedthrough3-1}"
#include "frame.h"

static void model_start(Inst *m) {
    m->i64[23] = 1;
    set_str(m, 25, "abc");
    set_bin(m, 27, (const fmi3Byte *)"\x0a\x0b\x0c", 3);
    m->f64[30] = 0.5;
    m->f64[32] = -1.0;
}

static void model_calc(Inst *m) {
    size_t k;
    fmi3Int32 sum = 0;
    m->f64[0] = m->time;
    m->f32[2] = m->f32[1];
    m->f64[4] = m->f64[3];
    m->i8[6] = m->i8[5];
    m->u8[8] = m->u8[7];
    m->i16[10] = m->i16[9];
    m->u16[12] = m->u16[11];
    m->i32[14] = m->i32[13];
    m->u32[16] = m->u32[15];
    m->i64[18] = m->i64[17];
    m->u64[20] = m->u64[19];
    m->b[22] = m->b[21];
    m->i64[24] = m->i64[23];
    m->i32[26] = m->s[25] ? (fmi3Int32)strlen(m->s[25]) : 0;
    for (k = 0; k < m->bin_len[27]; k++) sum += m->bin[27][k];
    m->u64[28] = m->bin_len[27];
    m->i32[29] = sum;
    m->f64[31] = m->f64[30];
}

static int model_step(Inst *m, double t, double h) {
    (void)h;
    return (m->f64[32] >= 0.0 && t >= m->f64[32]) ? 1 : 0;
}
