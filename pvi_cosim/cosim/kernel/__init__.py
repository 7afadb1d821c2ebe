"""The master's stepping loop in C (`step_kernel.c`), compiled at first use and driven chunk by chunk.

`library()` compiles the kernel with gcc into the build cache (keyed by a hash of the source, the
flags and the compiler; under a lock, so concurrent sweep workers build once) and loads it; it
returns None when the kernel cannot be had (no compiler, a failed build, not Linux, or
`PVI_COSIM_KERNEL=0`), and the master then uses its Python loop. `run(...)` takes the same plan as
`pvi_cosim.cosim.loop.run_loop` and gives the same result, bit for bit: the kernel makes the same FMI
calls in the same order and only moves doubles. It returns to Python after each chunk (at most
`CHUNK` steps, and at every progress mark), where the progress bar runs and Ctrl-C is looked at;
a failure the kernel reports is re-raised here with the Python loop's own code (`FmuInstance._fail`,
the guards' `observe`), so the messages are the same.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pvi_cosim.cosim.plan import StepPlan

SOURCE = Path(__file__).with_name("step_kernel.c")
CFLAGS = ["-std=c99", "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra"]
#: Steps per call of the kernel at most: a Ctrl-C or progress mark waits at most this long.
CHUNK = 1000

_FAILED, _NON_FINITE, _OUT_OF_RANGE, _INTERRUPTED = 1, 2, 3, 4
_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")

i64, i32, dbl, vp = ctypes.c_int64, ctypes.c_int32, ctypes.c_double, ctypes.c_void_p


class _Fmu(ctypes.Structure):
    _fields_ = [("component", vp), ("set_real", vp), ("do_step", vp), ("get_real", vp),
                ("in_vr", vp), ("n_in", i64), ("in_values", vp),
                ("out_vr", vp), ("n_out", i64), ("out_values", vp),
                ("copy_begin", i64), ("copy_end", i64), ("feed_begin", i64), ("feed_end", i64)]


class _Copy(ctypes.Structure):
    _fields_ = [("dst", vp), ("src", vp)]


class _Feed(ctypes.Structure):
    _fields_ = [("dst", vp), ("signal", i64)]


class _Signal(ctypes.Structure):
    _fields_ = [("base", vp), ("k0", i64), ("stride", i64)]


class _Span(ctypes.Structure):
    _fields_ = [("values", vp), ("n", i64)]


class _Range(ctypes.Structure):
    _fields_ = [("value", vp), ("lo", dbl), ("hi", dbl)]


class _Block(ctypes.Structure):
    _fields_ = [("src", vp), ("n", i64), ("offset", i64)]


class _Plan(ctypes.Structure):
    _fields_ = [("n_fmu", i64), ("fmus", vp), ("copies", vp), ("feeds", vp), ("signals", vp),
                ("n_finite", i64), ("finite", vp), ("n_range", i64), ("ranges", vp),
                ("n_blocks", i64), ("blocks", vp), ("record", vp), ("width", i64), ("stride", i64),
                ("start", dbl), ("step", dbl), ("jacobi", i64),
                ("interrupt", vp), ("beat", vp), ("in_step", vp), ("rows", vp),
                ("k", i64), ("left", i64), ("fail_fmu", i64), ("fail_call", i64), ("fail_status", i64)]


class Kernel:
    """The loaded kernel: `chunk_gil` keeps the GIL during the call (for FMUs that run Python,
    which would otherwise take it back on every call), `chunk_nogil` releases it (C FMUs: the
    watchdog thread and other threads run meanwhile)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        for loader, attr in ((ctypes.CDLL, "chunk_nogil"), (ctypes.PyDLL, "chunk_gil")):
            fn = loader(str(path)).pvi_run_chunk
            fn.argtypes = [ctypes.POINTER(_Plan), i64]
            fn.restype = ctypes.c_int
            setattr(self, attr, fn)
        size = ctypes.CDLL(str(path)).pvi_plan_size
        size.restype = i64
        if size() != ctypes.sizeof(_Plan):
            raise OSError(f"{path}: plan layout {size()} bytes, the ctypes mirror {ctypes.sizeof(_Plan)}")


_LOADED: dict[str, Kernel | None] = {}


def enabled() -> bool:
    """False when `PVI_COSIM_KERNEL=0` asks for the Python loop."""
    return os.environ.get("PVI_COSIM_KERNEL", "1").strip() not in ("0", "false", "no", "off")


def library() -> Kernel | None:
    """The compiled kernel, or None when it is disabled or cannot be built here (then the master
    uses its Python loop; nothing is printed, the run is the same, only slower)."""
    if not enabled() or not sys.platform.startswith("linux"):
        return None
    cc = os.environ.get("CC") or "gcc"
    key = _hash(cc)
    if key not in _LOADED:
        try:
            _LOADED[key] = Kernel(_build(cc, key))
        except (OSError, subprocess.SubprocessError):
            _LOADED[key] = None
    return _LOADED[key]


def _hash(cc: str) -> str:
    digest = hashlib.sha256()
    digest.update(f"{cc}:{' '.join(CFLAGS)}:{sys.platform}:".encode())
    digest.update(SOURCE.read_bytes())
    return digest.hexdigest()[:20]


def _build(cc: str, key: str) -> Path:
    from pvi_cosim.toolchain.build import _locked, build_dir

    out_dir = build_dir() / "kernel"
    target = out_dir / f"step_kernel-{key}.so"
    if target.is_file():
        return target
    with _locked(out_dir / ".kernel.lock"):
        if target.is_file():  # another process built it while we waited
            return target
        fd, partial = tempfile.mkstemp(dir=out_dir, prefix=".step_kernel-", suffix=".so.partial")
        os.close(fd)
        try:
            done = subprocess.run([cc, *CFLAGS, "-o", partial, str(SOURCE), "-lm"], capture_output=True,
                                  text=True, timeout=120)
            if done.returncode != 0:
                raise OSError(f"{cc} failed: {done.stderr.strip()[-300:]}")
            os.replace(partial, target)
        finally:
            if os.path.exists(partial):
                os.unlink(partial)
    return target


def _addr(obj: Any) -> int:
    return ctypes.addressof(obj)


def _array(struct: type, items: list[Any]) -> ctypes.Array:
    return (struct * max(1, len(items)))(*items)


def usable(inst: dict[str, Any]) -> bool:
    """True when every FMU's hot-path functions are still fmpy's C functions. Someone who replaced
    one with Python (a test injecting a status, the bench's profile) wants it called: Python loop."""
    return all(fmu.fast.is_native() for fmu in inst.values())


def _keeps_gil(inst: dict[str, Any]) -> bool:
    """Keep the GIL when an FMU runs Python (pythonfmu): it would take the GIL back on every call."""
    for fmu in inst.values():
        tool = fmu.info.model_description.generationTool or ""
        if "pythonfmu" in tool.lower():
            return True
    return False


def run(kernel: Kernel, plan: StepPlan, sigint: Any, watchdog: Any, phase: Any,
        bar: Callable[[int, int], None] | None, at: list[int]) -> int:
    """Take the plan's macro steps in the kernel; same contract as `pvi_cosim.cosim.loop.run_loop`
    (returns n_steps; on an exception `at[0]` holds the steps completed)."""
    algorithm, order, inst = plan.algorithm, plan.order, plan.inst
    in_port, out_port, copies, feeds, recorder = plan.in_port, plan.out_port, plan.copies, plan.feeds, plan.recorder
    start, step, n_steps = plan.grid.start, plan.grid.step, plan.grid.n_steps
    step_plan = plan
    keep: list[Any] = []  # every buffer the kernel points into stays alive until the run ends
    signals: list[Any] = []  # per distinct signal: its source (array or stream)
    signal_index: dict[int, int] = {}
    sig_structs: list[_Signal] = []
    fmus, cps, fds = [], [], []
    for c in order:
        fmu, ip, op = inst[c], in_port[c], out_port[c]
        cb = len(cps)
        for dst, di, src, si in copies[c]:
            cps.append(_Copy(_addr(dst) + 8 * di, _addr(src) + 8 * si))
        fb = len(fds)
        for f in feeds[c]:
            if id(f.values) not in signal_index:
                signal_index[id(f.values)] = len(signals)
                signals.append(f.values)
            fds.append(_Feed(_addr(f.port.values) + 8 * f.index, signal_index[id(f.values)]))
        fast = fmu.fast
        fmus.append(_Fmu(fast.component, fast.set_real_addr, fast.do_step_addr, fast.get_real_addr,
                         _addr(ip._vrs), ip.size, _addr(ip.values), _addr(op._vrs), op.size, _addr(op.values),
                         cb, len(cps), fb, len(fds)))
    # Signals: an array is read in place; a constant stream through one double with stride 0; any
    # other stream is evaluated into a buffer chunk by chunk.
    chunked: list[tuple[int, Any, np.ndarray]] = []
    for i, values in enumerate(signals):
        const = getattr(values, "constant", None)
        if const is not None:
            buf = np.array([const], dtype=float)
            sig_structs.append(_Signal(buf.ctypes.data, 0, 0))
        elif isinstance(values, np.ndarray):
            buf = np.ascontiguousarray(values, dtype=float)
            sig_structs.append(_Signal(buf.ctypes.data, 0, 1))
        else:
            buf = np.zeros(CHUNK)
            sig_structs.append(_Signal(buf.ctypes.data, 0, 1))
            chunked.append((i, values, buf))
        keep.append(buf)
    sig_array = _array(_Signal, sig_structs)
    # the structs were copied into the array: the kernel reads the array's elements, so update those
    streams = [(sig_array[i], v, b) for i, v, b in chunked]

    finite = [_Span(_addr(p.values), p.size) for p in (out_port[c] for c in order) if p.size]
    range_guard = step_plan.ranges
    ranges = [_Range(_addr(port.values) + 8 * idx, lo, hi) for _, port, idx, lo, hi in range_guard.watched] \
        if range_guard else []
    blocks = [_Block(_addr(values), size, offset) for values, offset, size in recorder.block_ports]
    interrupt = sigint.raw
    beat = ctypes.c_int64(-1 if watchdog is None else watchdog.beat)
    in_step = ctypes.c_int32(-1)
    rows = ctypes.c_int64(recorder.rows)
    arrays = [_array(_Fmu, fmus), _array(_Copy, cps), _array(_Feed, fds), sig_array, _array(_Span, finite),
              _array(_Range, ranges), _array(_Block, blocks)]
    keep += arrays
    plan = _Plan(len(fmus), *(_addr(a) for a in arrays[:4]), len(finite), _addr(arrays[4]), len(ranges),
                 _addr(arrays[5]), len(blocks), _addr(arrays[6]), recorder.data.ctypes.data, recorder.width,
                 recorder.stride, start, step, int(algorithm == "jacobi"), _addr(interrupt), _addr(beat),
                 _addr(in_step), _addr(rows), 0, recorder.stride, -1, -1, 0)
    chunk_fn = kernel.chunk_gil if _keeps_gil(inst) else kernel.chunk_nogil
    pointer = ctypes.byref(plan)

    # From here the watchdog and the recorder read the kernel's counters.
    recorder.share_rows(rows)
    if watchdog is not None:
        watchdog.follow(beat)
    phase.in_step = lambda: order[in_step.value] if in_step.value >= 0 else None
    mark = max(1, n_steps // 200)  # the Python loop's progress marks
    try:
        k = 0
        while k < n_steps:
            k_end = min(n_steps, k + CHUNK)
            if bar is not None:
                k_end = min(k_end, (k // mark + 1) * mark)
            for struct, stream, buf in streams:
                buf[: k_end - k] = stream.chunk(k, k_end)
                struct.k0 = k
            rc = chunk_fn(pointer, k_end)
            k = plan.k
            if rc == _FAILED:
                fmu = inst[order[plan.fail_fmu]]
                t = start + k * step
                call = _CALLS[plan.fail_call]
                fmu.time = t + step if plan.fail_call == 2 else t
                if plan.fail_call == 1:
                    call = f"fmi2DoStep({t:.6g}, {step:.6g})"
                raise fmu.fail(call, plan.fail_status)
            if rc == _NON_FINITE or rc == _OUT_OF_RANGE:
                guard = step_plan.finite if rc == _NON_FINITE else range_guard
                last = k - 1
                guard.observe(last, start + last * step + step)
                raise RuntimeError(f"step kernel: guard {type(guard).__name__} did not confirm step {last}")
            if rc == _INTERRUPTED or sigint.set:
                raise KeyboardInterrupt
            if rc != 0:
                raise RuntimeError(f"step kernel returned {rc}")
            if bar is not None and k % mark == 0:
                bar(k, n_steps)
    except BaseException:
        at[0] = plan.k
        raise
    finally:
        recorder.share_rows(None)
        if watchdog is not None:
            watchdog.follow(None)
            watchdog.beat = beat.value
    for fmu in inst.values():
        fmu.time = start + n_steps * step
    return n_steps
