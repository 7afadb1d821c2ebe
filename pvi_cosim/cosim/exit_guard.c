/* pvi-cosim's guard against exit() called inside an FMU (written for this project).
 *
 * While a run has FMUs loaded the guard is armed: an exit() from FMU code then runs this atexit
 * handler, which prints one line and ends the process with exit code 1 (simulation failed) instead
 * of the FMU's code (often 0, which would pass the run as complete with cases missing). Pure C on
 * purpose: the handler runs where the interpreter may no longer be usable. */
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static volatile int armed;
static char message[1024];
static size_t length;

static void guard(void) {
    if (!armed) return;
    if (length && write(2, message, length) < 0) { /* nothing left to report to */ }
    _exit(1);
}

int pvi_exit_guard_arm(const char *text) {
    static int registered;
    if (!registered) {
        if (atexit(guard) != 0) return -1;
        registered = 1;
    }
    length = strlen(text);
    if (length > sizeof message) length = sizeof message;
    memcpy(message, text, length);
    armed++;
    return 0;
}

void pvi_exit_guard_disarm(void) {
    if (armed > 0) armed--;
}
