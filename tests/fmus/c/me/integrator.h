/* x' = u with a continuous input u, and y = x + offset with a discrete Integer input `offset` (which may
 * change only in event mode). Model body shared by the FMI 2.0 and 3.0 frames. */
#define NVR 5
#define NX 1
#define NZ 0
static const unsigned STATE_VR[NX] = {0};
static const unsigned DER_VR[NX] = {1};
#include "frame.h"

enum { X, DER_X, U, Y, OFFSET };

static void model_start(Inst *m) {
    m->r[X] = 0.0;
    m->r[U] = 0.0;
    m->i[OFFSET] = 0;
}
static void model_init(Inst *m) { (void)m; }
static void model_derivatives(Inst *m) { m->r[DER_X] = m->r[U]; }
static void model_indicators(Inst *m, double z[]) { (void)m; (void)z; }
static void model_event(Inst *m) { (void)m; }
static void model_calc(Inst *m) { m->r[Y] = m->r[X] + m->i[OFFSET]; }
