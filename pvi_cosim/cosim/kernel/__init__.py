"""The master's stepping loop in C (`step_kernel.c`), compiled at first use and driven chunk by chunk.

`library()` compiles the kernel with gcc into the build cache (keyed by a hash of the source, the
flags and the compiler; under a lock, so concurrent sweep workers build once) and loads it; it
returns None when the kernel cannot be had (no compiler, a failed build, not Linux, or
`PVI_COSIM_KERNEL=0`), and the master then uses its Python loop. `KernelLoop` takes the same plan
as `pvi_cosim.cosim.loop.RealLoop` (laid out as a `KernelPlan`: the `kplan` struct, filled by field
name) and gives the same result, bit for bit: the kernel executes the same schedule of the
algorithm, makes the same FMI calls in the same order and only moves doubles. It returns to Python
after each chunk (at most `CHUNK` steps, and wherever the execution asks: progress marks,
observers), where Ctrl-C is looked at;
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
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pvi_cosim.cosim.plan import StepPlan

SOURCE = Path(__file__).with_name("step_kernel.c")
CFLAGS = ["-std=c99", "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra"]
#: Steps per call of the kernel at most: a Ctrl-C or progress mark waits at most this long.
CHUNK = 1000

_FAILED, _NON_FINITE, _OUT_OF_RANGE, _INTERRUPTED, _BAD_INPUT, _TERMINATED = 1, 2, 3, 4, 5, 6
_CALLS = ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")
_CALL_STEP, _CALL_GET = 1, 2

i64, i32, dbl, vp = ctypes.c_int64, ctypes.c_int32, ctypes.c_double, ctypes.c_void_p


class _Fmu(ctypes.Structure):
    _fields_ = [("component", vp), ("set_real", vp), ("do_step", vp), ("get_real", vp),
                ("in_vr", vp), ("n_in", i64), ("in_values", vp),
                ("out_vr", vp), ("n_out", i64), ("out_values", vp),
                ("copy_begin", i64), ("copy_end", i64), ("feed_begin", i64), ("feed_end", i64),
                ("every", i64), ("h", dbl)]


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


class _Op(ctypes.Structure):
    _fields_ = [("op", i32), ("fmu", i32)]


class _Plan(ctypes.Structure):
    _fields_ = [("n_fmu", i64), ("fmus", vp), ("copies", vp), ("feeds", vp), ("signals", vp),
                ("n_finite", i64), ("finite", vp), ("n_range", i64), ("ranges", vp),
                ("n_blocks", i64), ("blocks", vp), ("record", vp), ("width", i64), ("stride", i64),
                ("start", dbl), ("step", dbl), ("n_ops", i64), ("ops", vp),
                ("interrupt", vp), ("beat", vp), ("in_step", vp), ("rows", vp),
                ("k", i64), ("left", i64), ("fail_fmu", i64), ("fail_call", i64), ("fail_status", i64)]


class Kernel:
    """The loaded kernel: `chunk_gil` keeps the GIL during the call (for FMUs that run Python,
    which would otherwise take it back on every call), `chunk_nogil` releases it (C FMUs: the
    watchdog thread and other threads run meanwhile); `typed_gil` / `typed_nogil` the same for the
    typed kernel (`typed.py`)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        for loader, attr in ((ctypes.CDLL, "chunk_nogil"), (ctypes.PyDLL, "chunk_gil")):
            fn = loader(str(path)).pvi_run_chunk
            fn.argtypes = [ctypes.POINTER(_Plan), i64]
            fn.restype = ctypes.c_int
            setattr(self, attr, fn)
        from pvi_cosim.cosim.kernel.typed import TPlan

        for loader, attr in ((ctypes.CDLL, "typed_nogil"), (ctypes.PyDLL, "typed_gil")):
            fn = loader(str(path)).pvi_run_typed_chunk
            fn.argtypes = [ctypes.POINTER(TPlan), i64]
            fn.restype = ctypes.c_int
            setattr(self, attr, fn)
        for name, mirror in (("pvi_plan_size", _Plan), ("pvi_typed_plan_size", TPlan)):
            size = getattr(ctypes.CDLL(str(path)), name)
            size.restype = i64
            if size() != ctypes.sizeof(mirror):
                raise OSError(f"{path}: {name} {size()} bytes, the ctypes mirror {ctypes.sizeof(mirror)}")


_LOADED: dict[str, Kernel | None] = {}
_WHY: dict[str, str] = {}  # why a key's build failed: tests turn it into a failure, not a skip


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
        except (OSError, subprocess.SubprocessError) as exc:
            _LOADED[key] = None
            _WHY[key] = f"building {SOURCE.name} with {cc} failed: {exc}"
    return _LOADED[key]


def unavailable_reason() -> str | None:
    """Why `library()` is None here (None if the kernel loads)."""
    if not enabled():
        return "the step kernel is off (PVI_COSIM_KERNEL=0)"
    if not sys.platform.startswith("linux"):
        return f"the step kernel is built for Linux only; this platform is {sys.platform}"
    if library() is not None:
        return None
    return _WHY.get(_hash(os.environ.get("CC") or "gcc"), "the step kernel could not be loaded")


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


def _slot(buf: ctypes.Array, i: int) -> int:
    """The address of item `i` of the ctypes double array `buf`."""
    return ctypes.addressof(buf) + i * ctypes.sizeof(ctypes.c_double)


def _array(struct: type, items: list[Any]) -> ctypes.Array:
    return (struct * max(1, len(items)))(*items)


def usable(inst: dict[str, Any]) -> bool:
    """True when every unit has the C fast path and its hot-path functions are still fmpy's C
    functions. Someone who replaced one with Python (a test injecting a status, the bench's
    profile) wants it called: Python loop."""
    return all(getattr(fmu, "fast", None) is not None and fmu.fast.is_native() for fmu in inst.values())


def keeps_gil(inst: dict[str, Any]) -> bool:
    """Keep the GIL when an FMU runs Python (pythonfmu): it would take the GIL back on every call."""
    for fmu in inst.values():
        tool = fmu.info.model_description.generationTool or ""
        if "pythonfmu" in tool.lower():
            return True
    return False


class _Signals:
    """The distinct signals the feeds read, as the kernel's `ksignal`s: an array is read in place; a
    constant stream through one double with stride 0; any other stream is evaluated into a buffer
    chunk by chunk (`fill`)."""

    def __init__(self, plan: StepPlan) -> None:
        self.index: dict[int, int] = {}
        sources: list[Any] = []
        for c in plan.order:
            for f in plan.feeds[c]:
                if id(f.values) not in self.index:
                    self.index[id(f.values)] = len(sources)
                    sources.append(f.values)
        structs, self.keep, chunked = [], [], []
        for i, values in enumerate(sources):
            const = getattr(values, "constant", None)
            if const is not None:
                buf, stride = np.array([const], dtype=float), 0
            elif isinstance(values, np.ndarray):
                buf, stride = np.ascontiguousarray(values, dtype=float), 1
            else:
                buf, stride = np.zeros(CHUNK), 1
                chunked.append((i, values, buf))
            structs.append(_Signal(buf.ctypes.data, 0, stride))
            self.keep.append(buf)
        self.array = _array(_Signal, structs)
        # the structs were copied into the array: the kernel reads the array's elements, so update those
        self.streams = [(self.array[i], v, b) for i, v, b in chunked]

    def fill(self, k: int, k_end: int) -> None:
        for struct, stream, buf in self.streams:
            buf[: k_end - k] = stream.chunk(k, k_end)
            struct.k0 = k


class KernelPlan:
    """A `StepPlan` laid out for the kernel: the `kplan` struct and every array it points into (kept
    alive here for the run)."""

    def __init__(self, plan: StepPlan, interrupt: Any, beat: int) -> None:
        order, inst = plan.order, plan.inst
        fmus, copies, feeds = [], [], []
        self.signals = _Signals(plan)
        for c in order:
            fmu, ip, op = inst[c], plan.in_port[c], plan.out_port[c]
            copy_begin, feed_begin = len(copies), len(feeds)
            copies += [_Copy(_slot(dst, di), _slot(src, si)) for dst, di, src, si in plan.copies[c]]
            feeds += [_Feed(_slot(f.port.values, f.index), self.signals.index[id(f.values)]) for f in plan.feeds[c]]
            fast = fmu.fast
            fmus.append(_Fmu(component=fast.component, set_real=fast.set_real_addr, do_step=fast.do_step_addr,
                             get_real=fast.get_real_addr, in_vr=_addr(ip._vrs), n_in=ip.size,
                             in_values=_addr(ip.values), out_vr=_addr(op._vrs), n_out=op.size,
                             out_values=_addr(op.values), copy_begin=copy_begin, copy_end=len(copies),
                             feed_begin=feed_begin, feed_end=len(feeds), every=plan.every[c],
                             h=plan.grid.step * plan.every[c]))
        finite = [_Span(_addr(p.values), p.size) for p in (plan.out_port[c] for c in order) if p.size]
        ranges = [_Range(_slot(port.values, idx), lo, hi) for _, port, idx, lo, hi in plan.ranges.watched] \
            if plan.ranges else []
        rec = plan.recorder
        blocks = [_Block(_addr(values), size, offset) for values, offset, size in rec.block_ports]
        ops = [_Op(op, i) for op, i in plan.schedule]
        self.beat = ctypes.c_int64(beat)
        self.in_step = ctypes.c_int32(-1)
        self.rows = ctypes.c_int64(rec.rows)
        self.arrays = {name: _array(struct, items) for name, struct, items in (
            ("fmus", _Fmu, fmus), ("copies", _Copy, copies), ("feeds", _Feed, feeds), ("finite", _Span, finite),
            ("ranges", _Range, ranges), ("blocks", _Block, blocks), ("ops", _Op, ops))}
        a = {name: _addr(arr) for name, arr in self.arrays.items()}
        self.struct = _Plan(
            n_fmu=len(fmus), fmus=a["fmus"], copies=a["copies"], feeds=a["feeds"], signals=_addr(self.signals.array),
            n_finite=len(finite), finite=a["finite"], n_range=len(ranges), ranges=a["ranges"],
            n_blocks=len(blocks), blocks=a["blocks"], record=rec.data.ctypes.data, width=rec.width,
            stride=rec.stride, start=plan.grid.start, step=plan.grid.step, n_ops=len(ops), ops=a["ops"],
            interrupt=_addr(interrupt), beat=_addr(self.beat), in_step=_addr(self.in_step), rows=_addr(self.rows),
            k=0, left=rec.stride, fail_fmu=-1, fail_call=-1, fail_status=0)


class KernelLoop:
    """Takes the plan's base steps in the kernel; same contract as `pvi_cosim.cosim.loop.RealLoop`
    (`advance(k_end)`, `k` the steps completed, `close()` when the run ends). It returns to Python
    after each chunk of at most `CHUNK` steps, where Ctrl-C is looked at and a reported failure is
    raised by the Python loop's own code."""

    def __init__(self, kernel: Kernel, plan: StepPlan, sigint: Any, watchdog: Any, phase: Any) -> None:
        self.plan, self.sigint, self.watchdog = plan, sigint, watchdog
        self.kp = KernelPlan(plan, sigint.raw, -1 if watchdog is None else watchdog.beat)
        self.chunk = kernel.chunk_gil if keeps_gil(plan.inst) else kernel.chunk_nogil
        self.pointer = ctypes.byref(self.kp.struct)
        # From here the watchdog and the recorder read the kernel's counters.
        plan.recorder.share_rows(self.kp.rows)
        if watchdog is not None:
            watchdog.follow(self.kp.beat)
        in_step, order = self.kp.in_step, plan.order
        phase.in_step = lambda: order[in_step.value] if in_step.value >= 0 else None

    @property
    def k(self) -> int:
        return self.kp.struct.k

    def advance(self, k_end: int) -> None:
        struct, plan = self.kp.struct, self.plan
        while struct.k < k_end:
            k = struct.k
            stop = min(k_end, k + CHUNK)
            self.kp.signals.fill(k, stop)
            rc = self.chunk(self.pointer, stop)
            if rc == _FAILED:
                self._raise_failure()
            if rc == _NON_FINITE or rc == _OUT_OF_RANGE:
                guard = plan.finite if rc == _NON_FINITE else plan.ranges
                last = struct.k - 1
                guard.observe(last, plan.grid.t(last) + plan.grid.step)  # type: ignore[union-attr]
                raise RuntimeError(f"step kernel: guard {type(guard).__name__} did not confirm step {last}")
            if rc == _INTERRUPTED or self.sigint.set:
                raise KeyboardInterrupt
            if rc != 0:
                raise RuntimeError(f"step kernel returned {rc}")

    def _raise_failure(self) -> None:
        s, plan = self.kp.struct, self.plan
        c = plan.order[s.fail_fmu]
        fmu = plan.inst[c]
        t = plan.grid.t(s.k)
        h = plan.grid.step * plan.every[c]
        if s.fail_call == _CALL_STEP:
            raise fmu.step_error(t, h, s.fail_status)
        fmu.time = t + h if s.fail_call == _CALL_GET else t
        raise fmu.fail(_CALLS[s.fail_call], s.fail_status)

    def close(self) -> None:
        self.plan.recorder.share_rows(None)
        if self.watchdog is not None:
            self.watchdog.follow(None)
            self.watchdog.beat = self.kp.beat.value


def _addr(obj: Any) -> int:
    return ctypes.addressof(obj)
