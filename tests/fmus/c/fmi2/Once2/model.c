/* An FMU that may be instantiated once per process (canBeInstantiatedOnlyOncePerProcess="true"), as
 * tool-coupling FMUs are: it holds a process-wide resource (here an environment variable, which every
 * copy of the library in the process shares), and refuses a second instance while the first lives.
 * y = gain * u. */
#define NVR 3
#define GUID "{pvi-cosim-test-once2-1}"
#define MODEL_INSTANTIATE_CHECK once_acquire
#define MODEL_FREE_HOOK once_release
#include <stdlib.h>
static int once_acquire(void);
static void once_release(void);
#include "frame.h"

#define MARK "PVI_TEST_ONCE2_LIVE"

static int once_acquire(void) {
    const char *live = getenv(MARK);
    if (live && *live) return 0;
#ifdef _WIN32
    _putenv(MARK "=1");
#else
    setenv(MARK, "1", 1);
#endif
    return 1;
}

static void once_release(void) {
#ifdef _WIN32
    _putenv(MARK "=");
#else
    unsetenv(MARK);
#endif
}

static void model_start(Inst *m) { m->r[0] = 0.0; m->r[1] = 0.0; m->r[2] = 2.0; }
static void model_calc(Inst *m) { m->r[1] = m->r[2] * m->r[0]; }
static int model_step(Inst *m, double t, double h) { (void)m; (void)t; (void)h; return 0; }
