/* Misbehaves on purpose, for the crash-isolation tests: in the first step that starts at or after
 * `at_time` (or, with phase = 1, in fmi2ExitInitializationMode) it does what `mode` says:
 * 1 writes through a null pointer (SIGSEGV; an access violation on Windows), 2 calls abort(),
 * 3 calls exit(3), 4 hangs (sleeps forever). PVI_TEST_CRASH_INSTANTIATE=<mode> in the environment
 * makes it misbehave inside fmi2Instantiate instead, where no parameter can reach it yet.
 * Until then y = u + t. It logs (when logging is on) and prints to stderr what it is about to do. */
#define NVR 6
#define GUID "{pvi-cosim-test-crash2-1}"
#ifdef _WIN32
__declspec(dllimport) void __stdcall Sleep(unsigned long ms); /* kernel32; windows.h would take GUID */
#define SLEEP_A_WHILE() Sleep(1000)
#else
#include <unistd.h>
#define SLEEP_A_WHILE() sleep(1)
#endif
#include "frame.h"

enum { U, Y, AT_TIME, MODE, PHASE, DONE_INIT };
static int *volatile nowhere = NULL;

static void misbehave(Inst *m, int mode, const char *where) {
    if (mode <= 0) return;
    flog(m, fmi2OK, "logEvents", "misbehaving now: mode %d in %s at t=%g", mode, where, m->time);
    fprintf(stderr, "Crash2: mode %d in %s at t=%g\n", mode, where, m->time);
    fflush(stderr);
    if (mode == 1) *nowhere = 1;
    if (mode == 2) abort();
    if (mode == 3) exit(3);
    if (mode == 4) for (;;) SLEEP_A_WHILE();
}

static void model_start(Inst *m) {
    const char *env = getenv("PVI_TEST_CRASH_INSTANTIATE");
    m->r[U] = 0.0; m->r[Y] = 0.0; m->r[AT_TIME] = 0.5;
    m->i[MODE] = 0; m->i[PHASE] = 0; m->i[DONE_INIT] = 0;
    if (env && *env) misbehave(m, atoi(env), "fmi2Instantiate");
}

static void model_calc(Inst *m) {
    if (!m->i[DONE_INIT]) {
        m->i[DONE_INIT] = 1;
        if (m->i[PHASE] == 1) misbehave(m, m->i[MODE], "fmi2ExitInitializationMode");
    }
    m->r[Y] = m->r[U] + m->time;
}

static int model_step(Inst *m, double t, double h) {
    (void)h;
    if (m->i[PHASE] == 0 && t >= m->r[AT_TIME] - 1e-9) misbehave(m, m->i[MODE], "fmi2DoStep");
    return 0;
}
