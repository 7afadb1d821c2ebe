/* An FMU that misbehaves on request, for pvi-cosim's crash-safety tests (#25).
 * `mode` picks the misbehaviour, `at` the step (0-based) at which a doStep one strikes:
 *   1 exit(0) in doStep          2 segfault in fmi2Terminate   3 hang in fmi2Terminate
 *   4 chdir("/") in doStep       5 ANSI escapes in its log     6 abort() in fmi2FreeInstance
 *   7 SIGKILL itself in doStep */
#define NVR 4
#define GUID "{pvi-cosim-test-misbehave2-1}"
#define MODEL_END_HOOKS
#include <signal.h>
#include <unistd.h>
#include "frame.h"

enum { Y = 0, MODE = 1, AT = 2, STEPS = 3 };

static void model_start(Inst *m) { m->r[Y] = 0; m->i[MODE] = 0; m->i[AT] = 0; m->i[STEPS] = 0; }
static void model_calc(Inst *m) { (void)m; }

static int model_step(Inst *m, double t, double h) {
    int k = m->i[STEPS]++;
    m->r[Y] = t + h;
    if (k != m->i[AT]) return 0;
    switch (m->i[MODE]) {
    case 1: exit(0);
    case 4: if (chdir("/") != 0) return 1; break;
    case 5:
        if (m->cb.logger) m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Warning, "logEvents",
                                       "\x1b[2J\x1b]0;owned\x07\x1b[31mred alert\x1b[0m");
        return 1;
    case 7: raise(SIGKILL); break;
    default: break;
    }
    return 0;
}

static void model_terminate(Inst *m) {
    if (m->i[MODE] == 2) raise(SIGSEGV);
    if (m->i[MODE] == 3) for (;;) sleep(1);
}

static void model_free(Inst *m) {
    if (m->i[MODE] == 6) abort();
}
