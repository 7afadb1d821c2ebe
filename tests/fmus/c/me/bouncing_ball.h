/* A ball dropped from h = 1 m (g = 9.81 m/s2) bouncing with restitution e: one event indicator z = h;
 * at a crossing with v < 0 the velocity becomes -e v. Model body shared by the FMI 2.0 and 3.0 frames. */
#define NVR 7
#define NX 2
#define NZ 1
static const unsigned STATE_VR[NX] = {0, 2};
static const unsigned DER_VR[NX] = {1, 3};
#include "frame.h"

enum { H, DER_H, V, DER_V, G, E, BOUNCES };

static void model_start(Inst *m) {
    m->r[H] = 1.0;
    m->r[V] = 0.0;
    m->r[G] = 9.81;
    m->r[E] = 0.7;
    m->i[BOUNCES] = 0;
}
static void model_init(Inst *m) { (void)m; }
static void model_derivatives(Inst *m) {
    m->r[DER_H] = m->r[V];
    m->r[DER_V] = -m->r[G];
}
static void model_indicators(Inst *m, double z[]) { z[0] = m->r[H]; }
static void model_event(Inst *m) {
    if (m->r[H] <= 0.0 && m->r[V] < 0.0) {
        m->r[V] = -m->r[E] * m->r[V];
        m->i[BOUNCES] += 1;
        m->values_changed = 1;
    }
}
static void model_calc(Inst *m) { (void)m; }
