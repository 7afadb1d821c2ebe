/* A counter that steps up by one at time events every `period` seconds from the start: no states,
 * no event indicators, only nextEventTime. Model body shared by the FMI 2.0 and 3.0 frames. */
#define NVR 3
#define NX 0
#define NZ 0
static const unsigned STATE_VR[1] = {0};
static const unsigned DER_VR[1] = {0};
#include "frame.h"

enum { COUNTER, PERIOD, START };  /* START: the start time (internal) */

static void model_start(Inst *m) {
    m->i[COUNTER] = 0;
    m->r[PERIOD] = 1.0;
}
static void model_init(Inst *m) {
    m->next_defined = 1;
    m->next_time = m->time + m->r[PERIOD];
    m->r[START] = m->time;
}
static void model_derivatives(Inst *m) { (void)m; }
static void model_indicators(Inst *m, double z[]) { (void)m; (void)z; }
static void model_event(Inst *m) {
    if (m->next_defined && m->time >= m->next_time) {
        m->i[COUNTER] += 1;
        m->next_time = m->r[START] + (m->i[COUNTER] + 1) * m->r[PERIOD];
    }
}
static void model_calc(Inst *m) { (void)m; }
