"""SIGINT, SIGTERM, SIGHUP and SIGUSR1, handled the same way for a whole command.

SIGHUP (the terminal closed, an ssh session dropped) and SIGUSR1 (batch systems' "time is nearly
up") would otherwise kill the process with nothing written and the extracted FMUs left behind; they
end a run exactly as SIGTERM does.

Python raises KeyboardInterrupt wherever the main thread happens to be, so a Ctrl-C could land
between a case's last step and its CSV, inside a write, or in a `finally` that was about to clean
up. Instead, one handler (installed by the CLI for the whole command, or by the first region
entered in library use) sets a flag, and what it does beyond that depends on the region the main
thread is in:

- outside any region (set-up, figures): raise KeyboardInterrupt at once;
- `region("defer")` (a case from its first step to its last file, every atomic write): only set
  the flag; the code checks it at safe points, and leaving the outermost region with the flag set
  while nothing outside defers raises KeyboardInterrupt there;
- `region("breakable")` (FMU calls): the first signal sets the flag (the master stops after the
  step in progress), a second raises KeyboardInterrupt (to break into a call that never returns).

The flag is never cleared during a command, so a signal is never lost however late it comes.
`PVI_COSIM_TEST_SIGNAL=point[:SIGNAL[:count]]` delivers signals at a named point (`checkpoint`),
so tests can interrupt at chosen moments instead of racing a timer.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
from collections.abc import Iterator

_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGUSR1)


class SigintFlag:
    """Set by the first handled signal of the command."""

    def __init__(self) -> None:
        self.set = False
        self.name = "Ctrl-C"
        #: the same flag as a C int, which the master's C kernel reads after every step
        self.raw = ctypes.c_int32(0)

    @property
    def by(self) -> str:
        """" by SIGTERM" (nothing for Ctrl-C), for messages."""
        return "" if self.name == "Ctrl-C" else f" by {self.name}"


class _State:
    def __init__(self) -> None:
        self.flag = SigintFlag()
        self.modes: list[str] = []
        self.installed: dict[int, object] | None = None


_state = _State()


def flag() -> SigintFlag:
    """The current command's flag."""
    return _state.flag


def _handler(signum: int, frame: object) -> None:
    first = not _state.flag.set
    _state.flag.set = True
    _state.flag.raw.value = 1
    if first:
        _state.flag.name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
    mode = _state.modes[-1] if _state.modes else None
    if mode == "defer" or (mode == "breakable" and first):
        return
    raise KeyboardInterrupt


def _install() -> bool:
    """Install the handler (fresh flag) where the handlers are still Python's defaults; True if done."""
    if _state.installed is not None or threading.current_thread() is not threading.main_thread():
        return False
    previous = {sig: signal.getsignal(sig) for sig in _SIGNALS}
    default = {signal.SIGINT: signal.default_int_handler}
    mine = {sig: previous[sig] for sig in _SIGNALS if previous[sig] is default.get(sig, signal.SIG_DFL)}
    if not mine:
        return False  # someone else (a test runner, an embedding application) handles them
    _state.flag = SigintFlag()
    _state.installed = mine
    for sig in mine:
        signal.signal(sig, _handler)
    return True


def _uninstall() -> None:
    for sig, previous in (_state.installed or {}).items():
        signal.signal(sig, previous)
    _state.installed = None


@contextlib.contextmanager
def installed(final: bool = False) -> Iterator[SigintFlag]:
    """Handle SIGINT and SIGTERM as described above for the duration (the CLI: a whole command).

    `final`: the process ends after this (the console script): ignore both signals from then on
    instead of restoring the defaults, which would kill it with 130/143 after it chose its exit code."""
    mine = _install()
    try:
        yield _state.flag
    finally:
        if mine and final:
            for sig in _SIGNALS:
                signal.signal(sig, signal.SIG_IGN)
            _state.installed = None
        elif mine:
            _uninstall()


class region:  # noqa: N801 - used like a function: `with interrupts.region("defer"):`
    """Enter a "defer" or "breakable" region (see the module doc); yields the flag."""

    def __init__(self, mode: str) -> None:
        if mode not in ("defer", "breakable"):
            raise ValueError(mode)
        self.mode = mode
        self._mine = False
        self._active = False

    def __enter__(self) -> SigintFlag:
        # Handlers run in the main thread only: a region in another thread (the watchdog writing
        # partial results, a dask worker's thread) does not change what a signal does.
        self._active = threading.current_thread() is threading.main_thread()
        if self._active:
            self._mine = _install()
            _state.modes.append(self.mode)
        return _state.flag

    def __exit__(self, exc_type: object, *rest: object) -> None:
        if not self._active:
            return
        # The first statement: a signal before it is still raised inside the region's `with`.
        _state.modes.pop()
        if self._mine:
            _uninstall()
        if (_state.flag.set and not _state.modes and exc_type is None and self.mode == "defer"
                and _state.installed is not None):
            raise KeyboardInterrupt  # the signal held back by the region, delivered where it is safe


_test_hook = os.environ.get("PVI_COSIM_TEST_SIGNAL", "")


def checkpoint(point: str) -> None:
    """A named moment at which a test may have signals delivered (PVI_COSIM_TEST_SIGNAL)."""
    if not _test_hook:
        return
    name, _, rest = _test_hook.partition(":")
    if name != point:
        return
    signame, _, count = rest.partition(":")
    sig = getattr(signal, signame or "SIGINT")
    for _ in range(int(count or 1)):
        signal.raise_signal(sig)
