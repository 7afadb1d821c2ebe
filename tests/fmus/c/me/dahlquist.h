/* Dahlquist's test equation x' = -k x, x(0) = x0. Model body shared by the FMI 2.0 and 3.0 frames. */
#define NVR 4
#define NX 1
#define NZ 0
static const unsigned STATE_VR[NX] = {0};
static const unsigned DER_VR[NX] = {1};
#include "frame.h"

enum { X, DER_X, K, X0 };

static void model_start(Inst *m) {
    m->r[K] = 1.0;
    m->r[X0] = 1.0;
}
static void model_init(Inst *m) { m->r[X] = m->r[X0]; }
static void model_derivatives(Inst *m) { m->r[DER_X] = -m->r[K] * m->r[X]; }
static void model_indicators(Inst *m, double z[]) { (void)m; (void)z; }
static void model_event(Inst *m) { (void)m; }
static void model_calc(Inst *m) { (void)m; }
