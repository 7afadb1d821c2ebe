"""Guards of a running simulation that live outside its loop: the step watchdog and Ctrl-C.

**Step watchdog.** An FMU call that never returns (a doStep stuck in a loop, a deadlock in the FMU's
library) cannot be abandoned from Python: the call runs in the main thread inside a ctypes call into
the FMU's C code, and a thread cannot be killed. `StepWatchdog` is a daemon thread that watches a
heartbeat the master bumps after every macro step. When no step completes within `timeout` seconds
it names the stuck FMU, the time and the FMU's last log messages, hands the rows recorded so far to
`on_timeout` (the runner writes them as a partial CSV and metrics.json), prints one line on stderr
and ends the process with `os._exit(1)` — the only way out of a call that will not return. The
monitor needs the GIL only briefly, which it gets while the stuck call sleeps, waits or runs Python
code (pythonfmu slaves). A C FMU spinning while holding the GIL would defeat it; running each case
in a child process would not, at the cost of copying every result across (not done: see
docs/master.md).

**Ctrl-C.** Python raises KeyboardInterrupt wherever the main thread happens to be, which in a
co-simulation is usually inside an FMU's own Python code (pythonfmu), where it turns into an FMI
error status and the run would be reported as a failed FMU. `pvi_cosim.core.interrupts` makes the first
Ctrl-C set a flag the master checks between steps, so the run ends cleanly as "interrupted" after the
step in progress; a second Ctrl-C raises KeyboardInterrupt at once (for an FMU that never returns).
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading
import time
from collections.abc import Callable

from pvi_cosim.core.errors import EXIT_SIMULATION_FAILED


class StepWatchdog:
    """Ends the process when no macro step completes within `timeout` seconds.

    `describe()` returns the one-line reason (called on the monitor thread when the timeout fires);
    `on_timeout(message)` should write the partial results and must not block for long. While
    `defer()` is true the watchdog holds off: the master is waiting on an FMU server process, whose
    own timeout ends that call without ending the process (`pvi_cosim.fmi.remote`).
    """

    def __init__(self, timeout: float, describe: Callable[[], str],
                 on_timeout: Callable[[str], None] | None = None, defer: Callable[[], bool] | None = None) -> None:
        if not timeout > 0:
            raise ValueError("step timeout must be positive")
        self.timeout = float(timeout)
        self.describe = describe
        self.on_timeout = on_timeout
        self.defer = defer
        self._beat = -1  # the master writes the index of the last completed step here
        self._counter: ctypes.c_int64 | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def beat(self) -> int:
        """The last completed step (while the C kernel runs, read from its counter)."""
        return self._counter.value if self._counter is not None else self._beat

    @beat.setter
    def beat(self, k: int) -> None:
        self._beat = k

    def follow(self, counter: ctypes.c_int64 | None) -> None:
        """Read the heartbeat from `counter` (the C kernel's) from now on; None: back to `observe`."""
        self._counter = counter

    def observe(self, k: int, t: float) -> None:
        self._beat = k

    def start(self) -> StepWatchdog:
        self._thread = threading.Thread(target=self._watch, name="pvi-step-watchdog", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def __enter__(self) -> StepWatchdog:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _watch(self) -> None:
        poll = min(0.25, self.timeout / 4)
        last, since = self.beat, time.monotonic()
        while not self._stop.wait(poll):
            beat = self.beat
            now = time.monotonic()
            if beat != last:
                last, since = beat, now
            elif now - since > self.timeout and not (self.defer is not None and self.defer()):
                self._fire()
                return

    def _fire(self) -> None:
        try:
            message = self.describe()
        except Exception as exc:  # noqa: BLE001 - the process must still end
            message = f"step timeout ({self.timeout:g} s) exceeded ({exc})"
        try:
            if self.on_timeout is not None:
                self.on_timeout(message)
        except BaseException as exc:  # noqa: BLE001 - report, then exit all the same
            message += f" (writing the partial results failed: {exc})"
        try:
            sys.stdout.flush()
            print(f"pvi-cosim: error: {message}", file=sys.stderr, flush=True)
        finally:
            os._exit(EXIT_SIMULATION_FAILED)
