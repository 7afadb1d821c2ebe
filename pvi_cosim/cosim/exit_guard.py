"""`exit()` inside an FMU must not end pvi-cosim with the FMU's exit code.

C's exit() runs the C atexit handlers and ends the process; Python's own `atexit` and `finally`
blocks never run, so a run whose FMU calls exit(0) would end with 0 and cases missing. While FMUs
are loaded (`armed()`, entered by the master around a run) a small C handler (`exit_guard.c`,
compiled at first use like the step kernel) is armed: it prints one line and ends the process with
exit code 1. The rows computed so far are in the case's rows file (`pvi_cosim.cosim.case_files`).
Without a C compiler the guard is absent and nothing else changes.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

SOURCE = Path(__file__).with_name("exit_guard.c")
MESSAGE = (b"pvi-cosim: error: an FMU called exit() during the run; the run did not complete (rows "
           b"computed so far are in the case's .partial.npy file)\n")
_LOADED: list[ctypes.PyDLL | None] = []


def _build() -> Path:
    from pvi_cosim.toolchain.build import _locked, build_dir

    cc = os.environ.get("CC") or "gcc"
    key = hashlib.sha256(cc.encode() + SOURCE.read_bytes()).hexdigest()[:16]
    out_dir = build_dir() / "kernel"
    target = out_dir / f"exit_guard-{key}.so"
    if target.is_file():
        return target
    with _locked(out_dir / ".exit_guard.lock"):
        if target.is_file():
            return target
        fd, partial = tempfile.mkstemp(dir=out_dir, prefix=".exit_guard-", suffix=".so.partial")
        os.close(fd)
        try:
            done = subprocess.run([cc, "-std=c99", "-O1", "-shared", "-fPIC", "-o", partial, str(SOURCE)],
                                  capture_output=True, text=True, timeout=60)
            if done.returncode != 0:
                raise OSError(f"{cc} failed: {done.stderr.strip()[-300:]}")
            os.replace(partial, target)
        finally:
            if os.path.exists(partial):
                os.unlink(partial)
    return target


def library() -> ctypes.PyDLL | None:
    """The guard's library (PyDLL: its calls keep the GIL, so arming is serialised), or None."""
    if not _LOADED:
        lib = None
        if sys.platform.startswith("linux"):
            try:
                lib = ctypes.PyDLL(str(_build()))
                lib.pvi_exit_guard_arm.argtypes = [ctypes.c_char_p]
                lib.pvi_exit_guard_arm.restype = ctypes.c_int
                lib.pvi_exit_guard_disarm.restype = None
            except (OSError, subprocess.SubprocessError):
                lib = None
        _LOADED.append(lib)
    return _LOADED[0]


@contextlib.contextmanager
def armed() -> Iterator[None]:
    """Within: an exit() from FMU code ends the process with code 1 and one line (see the module doc)."""
    lib = library()
    ok = lib is not None and lib.pvi_exit_guard_arm(MESSAGE) == 0
    try:
        yield
    finally:
        if ok and lib is not None:
            lib.pvi_exit_guard_disarm()
