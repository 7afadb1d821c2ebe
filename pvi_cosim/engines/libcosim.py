"""Run a `System` in OSP libcosim (libcosimpy): a second, independent master as a cross-check.

libcosim's fixed-step algorithm is Jacobi (every slave steps on the values of t_k, then the
connections are transferred), so a run here must equal our master's `algorithm="jacobi"` for the
same FMUs. The pieces map onto libcosim's own:

- components -> `CosimLocalSlave`s; parameters -> initial values (applied before initialization);
- connections -> `connect_real_variables`;
- disturbance signals -> an override manipulator: before step k the value `signal[k]` is queued and
  libcosim applies it when step k commences, after initialization, so it is held over
  [t_k, t_k+1] exactly as our master's zero-order hold;
- recorded and limited variables -> a buffered time-series observer, read every `_CHUNK` steps
  (memory is bounded by the chunk and the record, not the run length).

The per-step value injection and the sample read-out call libcosimc's C functions with preallocated
ctypes buffers through a handle of our own on the library (libcosimpy's wrappers re-declare the C
signature and allocate arrays on every call, which would make libcosim look slower than it is); the
manipulator and observer are passed by their public `ptr()`, the steps are libcosimpy's own
`CosimExecution.step`. What libcosim cannot do here is refused with BadInput: the `sampled`
(Gauss-Seidel) algorithm, components at their own rate, a start time other than 0, custom observers,
FMI 3.0 components and anything but Reals.
"""

from __future__ import annotations

import ctypes
import math
import os
import time as _time
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core import interrupts
from pvi_cosim.core.errors import BadInput, SimulationError
from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.cosim.progress import progress_bar
from pvi_cosim.cosim.validate import Checked, validate
from pvi_cosim.engines.base import Capabilities
from pvi_cosim.fmi.fmu import coerce

_CHUNK = 1000  # steps between reads of the time-series observer


class _Refused(Exception):
    """libcosim refused to load, set or connect something: the run fails with this message."""


class _StepFailed(Exception):
    def __init__(self, k: int, detail: str) -> None:
        super().__init__(detail)
        self.k, self.detail = k, detail


def _clib() -> ctypes.CDLL:
    """Our own handle on libcosimc (the library file libcosimpy ships): our argtypes must not clash
    with libcosimpy's, which it re-declares per call on the function objects of its own handle."""
    import libcosimpy

    folder = Path(libcosimpy.__file__).parent / "libcosimc"
    name = "cosimc.dll" if os.name == "nt" else "libcosimc.so"
    # CDLL (not PyDLL): a step must release the GIL, or libcosim's worker threads could not enter
    # the pythonfmu slaves' interpreter.
    lib = ctypes.CDLL(str(folder / name) if (folder / name).is_file() else name)
    u32p, dp, i64p = ctypes.POINTER(ctypes.c_uint32), ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int64)
    lib.cosim_manipulator_slave_set_real.argtypes = [ctypes.c_void_p, ctypes.c_int, u32p, ctypes.c_size_t, dp]
    lib.cosim_manipulator_slave_set_real.restype = ctypes.c_int
    lib.cosim_observer_slave_get_real_samples.argtypes = [
        ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t, dp, i64p, i64p]
    lib.cosim_observer_slave_get_real_samples.restype = ctypes.c_int64
    lib.cosim_last_error_message.argtypes = []
    lib.cosim_last_error_message.restype = ctypes.c_char_p
    return lib


def _ptr(obj: Any) -> int:
    return ctypes.cast(obj.ptr(), ctypes.c_void_p).value or 0


def check(system: System, options: RunOptions) -> Checked:
    """Our validation, then what libcosim cannot carry; BadInput naming the key."""
    if options.algorithm != "jacobi":
        raise BadInput(f"experiment.algorithm: {options.algorithm!r} is not available with --engine libcosim "
                       "(its fixed-step algorithm is Jacobi); use --set experiment.algorithm=jacobi")
    if list(options.observers):
        raise BadInput("observers: the libcosim engine takes no custom observers")
    if options.start != 0.0:
        raise BadInput(f"experiment.start: the libcosim engine starts at 0 (got {options.start:g})")
    checked = validate(system, options)
    step_ns = round(options.step * 1e9)
    if step_ns < 1 or abs(step_ns * 1e-9 - options.step) > 1e-12 * options.step:
        raise BadInput(f"experiment.step: {options.step:g} s is not a whole number of nanoseconds "
                       "(libcosim's time unit)")
    infos = checked.infos
    for name, info in infos.items():
        if info.version != "2.0":
            raise BadInput(f"components.{name}: {info.path.name} is FMI {info.version}; --engine libcosim runs "
                           "FMI 2.0 FMUs here, our master (--engine ours) runs both")
        if checked.isolation.get(name, "in-process") != "in-process":
            raise BadInput(f"components.{name}: isolation {checked.isolation[name]}: --engine libcosim loads "
                           "FMUs in its own process; our master (--engine ours) runs them out of process")
        if info.interface(system.component(name).interface) != "co-simulation":
            raise BadInput(f"components.{name}.interface: --engine libcosim runs co-simulation FMUs; our master "
                           "(--engine ours) runs Model Exchange FMUs through its solvers")
        if checked.every[name] != 1:
            raise BadInput(f"components.{name}.step: --engine libcosim steps every component at experiment.step; "
                           "our master (--engine ours) runs components at their own rates")
    for i, conn in enumerate(system.connections):
        types = {infos[r.component].variable(r.variable).type for r in (conn.source, conn.target)}
        if types != {"Real"} or conn.convert is not None or conn.scale is not None:
            raise BadInput(f"connections.{i}: --engine libcosim connects Reals as they are (no other types, "
                           "convert: or scale:); our master (--engine ours) does")
    for ref in [*checked.record, *checked.limits]:
        if infos[ref.component].variable(ref.variable).type != "Real":
            raise BadInput(f"{ref}: only Real variables can be recorded or limited")
    return checked


class _Feeds:
    """The signals as override values: per slave, its input value references, a value buffer and the
    rows of values to write before each step."""

    def __init__(self, checked: Checked, index: dict[str, int]) -> None:
        by_slave: dict[str, list[tuple[int, np.ndarray]]] = {}
        for name, refs in checked.inputs.items():
            values = np.ascontiguousarray(checked.signals[name], dtype=float)
            for ref in refs:
                by_slave.setdefault(ref.component, []).append(
                    (checked.infos[ref.component].variable(ref.variable).vr, values))
        self.slaves = []
        for comp, rows in by_slave.items():
            vrs = (ctypes.c_uint32 * len(rows))(*[vr for vr, _ in rows])
            buf = (ctypes.c_double * len(rows))()
            table = np.stack([v for _, v in rows], axis=1).tolist()  # row k: the values before step k
            self.slaves.append((index[comp], vrs, len(rows), buf, table))

    def write(self, lib: ctypes.CDLL, manipulator: int, k: int) -> None:
        for slave, vrs, n, buf, table in self.slaves:
            buf[:] = table[k]
            if lib.cosim_manipulator_slave_set_real(manipulator, slave, vrs, n, buf) != 0:
                raise _StepFailed(k, f"override of signals on slave {slave}: {_last_error(lib)}")


class _Record:
    """The observed variables (recorded, limited and every connected output, which is checked for
    non-finite values like our master's FiniteGuard), read from the time-series observer."""

    def __init__(self, checked: Checked, index: dict[str, int]) -> None:
        self.checked, self.index = checked, index
        self.observed: list[VarRef] = []
        for ref in [*checked.record, *checked.limits, *(c.source for c in checked.connections)]:
            if ref not in self.observed:
                self.observed.append(ref)
        self.vr = {ref: checked.infos[ref.component].variable(ref.variable).vr for ref in self.observed}
        rows = checked.grid.n_steps // checked.stride + 1
        self.data = np.full((rows, len(checked.record)), np.nan)
        self.col = {ref: j for j, ref in enumerate(checked.record)}
        self.values = (ctypes.c_double * (_CHUNK + 1))()
        self.steps = (ctypes.c_int64 * (_CHUNK + 1))()
        self.times = (ctypes.c_int64 * (_CHUNK + 1))()
        self.next = 0  # the first step not read yet (0: the values after initialization)

    def read(self, lib: ctypes.CDLL, observer: int, last: int) -> tuple[int, VarRef, float] | None:
        """Read steps `next` .. `last`, record their rows and check the limits; the first step whose
        value is out of range or non-finite as (step, variable, value), or None."""
        first, count = self.next, last + 1 - self.next
        if count <= 0 or not self.observed:
            return None
        got: dict[VarRef, np.ndarray] = {}
        for ref in self.observed:
            n = lib.cosim_observer_slave_get_real_samples(observer, self.index[ref.component], self.vr[ref], first,
                                                          count, self.values, self.steps, self.times)
            if n != count or self.steps[0] != first or self.steps[count - 1] != last:
                raise RuntimeError(f"libcosim time-series observer returned {n} samples of {ref} "
                                   f"for steps {first}..{last}")
            got[ref] = np.frombuffer(self.values, dtype=float, count=count).copy()
        self.next = last + 1
        bad: tuple[int, VarRef, float] | None = None
        for ref, v in got.items():
            lo, hi = self.checked.limits.get(ref, (-math.inf, math.inf))
            viol = np.flatnonzero(~((v >= lo) & (v <= hi)))  # NaN fails both comparisons
            if viol.size and (bad is None or first + int(viol[0]) < bad[0]):
                bad = (first + int(viol[0]), ref, float(v[viol[0]]))
        stride = self.checked.stride
        for s in range(-(-first // stride) * stride, (last if bad is None else bad[0]) + 1, stride):
            for ref, j in self.col.items():
                self.data[s // stride, j] = got[ref][s - first]
        return bad

    def result(self, n_rows: int, status: str, message: str | None, failed_at: float | None, steps: int,
               wall: float) -> RunResult:
        grid, stride = self.checked.grid, self.checked.stride
        columns = {str(ref): self.data[:n_rows, j].copy() for ref, j in self.col.items()}
        for name, v in self.checked.signals.items():
            columns[name] = np.asarray(v, dtype=float)[: (n_rows - 1) * stride + 1: stride].copy()
        error = SimulationError(message, time=failed_at) if status in ("failed", "unstable") and message else None
        return RunResult(time=grid.start + np.arange(n_rows) * stride * grid.step, columns=columns, status=status,
                         message=message, error=error, failed_at=failed_at, wall_time_s=wall, steps=steps, log={})


class _Run:
    """One run in libcosim: the execution, its slaves, the override manipulator and the observer."""

    def __init__(self, checked: Checked) -> None:
        try:
            from libcosimpy.CosimEnums import CosimVariableType
            from libcosimpy.CosimExecution import CosimExecution
            from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
            from libcosimpy.CosimManipulator import CosimManipulator
            from libcosimpy.CosimObserver import CosimObserver
            from libcosimpy.CosimSlave import CosimLocalSlave
        except ImportError as exc:
            raise BadInput(f"--engine libcosim needs libcosimpy (pip install libcosimpy==0.0.6): {exc}") from None
        self.checked = checked
        self.lib = _clib()
        log_output_level(CosimLogLevel.WARNING)
        self.execution = CosimExecution.from_step_size(round(checked.grid.step * 1e9))
        self.keep: list[Any] = []  # libcosimpy objects free their C side when collected
        self.index = self._add_slaves(CosimLocalSlave)
        manipulator = CosimManipulator.create_override()
        observer = CosimObserver.create_time_series(buffer_size=_CHUNK + 2)
        self.keep += [manipulator, observer]
        self.execution.add_manipulator(manipulator)
        self.execution.add_observer(observer)
        self.manipulator, self.observer = _ptr(manipulator), _ptr(observer)
        self.feeds = _Feeds(checked, self.index)
        self.record = _Record(checked, self.index)
        for ref in self.record.observed:
            if not observer.start_time_series(self.index[ref.component], self.record.vr[ref], CosimVariableType.REAL):
                raise _Refused(f"{ref}: libcosim cannot observe it: {_last_error(self.lib)}")

    def _add_slaves(self, slave_cls: Any) -> dict[str, int]:
        """Load the slaves, set their parameters as initial values and connect them; their indices."""
        ex, infos, lib = self.execution, self.checked.infos, self.lib
        index: dict[str, int] = {}
        setters = {"Real": ex.real_initial_value, "Integer": ex.integer_initial_value,
                   "Boolean": ex.boolean_initial_value, "String": ex.string_initial_value}
        for comp in self.checked.system.components:
            slave = slave_cls(fmu_path=str(comp.fmu.resolve()), instance_name=comp.name)
            self.keep.append(slave)
            idx = ex.add_local_slave(slave)
            if idx < 0:
                raise _Refused(f"{comp.name}: libcosim cannot load {comp.fmu.name}: {_last_error(lib)}")
            index[comp.name] = idx
            for name, value in comp.parameters.items():
                var = infos[comp.name].variable(name)
                if not setters[var.type](idx, var.vr, coerce(var, value)):
                    raise _Refused(f"{comp.name}: libcosim refused parameter {name} = {value!r}: {_last_error(lib)}")
        for conn in self.checked.connections:
            src = infos[conn.source.component].variable(conn.source.variable)
            dst = infos[conn.target.component].variable(conn.target.variable)
            if ex.connect_real_variables(index[conn.source.component], src.vr,
                                         index[conn.target.component], dst.vr) < 0:
                raise _Refused(f"connection {conn.source} -> {conn.target}: libcosim refused it: {_last_error(lib)}")
        return index

    def close(self) -> None:
        """Free the execution before the slaves, manipulator and observer it uses."""
        del self.execution
        self.keep.clear()

    def simulate(self, progress: Any, wall0: float) -> RunResult:
        grid, lib, record = self.checked.grid, self.lib, self.record
        n, start, step = grid.n_steps, grid.start, grid.step
        status, message, failed_at, k = "ok", None, None, 0
        unstable_at: int | None = None
        bar = progress_bar(progress, n)
        every = max(1, n // 200)
        flag = interrupts.flag()
        try:
            while k < n:
                if flag.set:  # a signal held back by the runner's region (pvi_cosim.core.interrupts)
                    raise KeyboardInterrupt
                m = min(_CHUNK, n - k)
                for i in range(k, k + m):
                    self.feeds.write(lib, self.manipulator, i)
                    if not self.execution.step(1):
                        raise _StepFailed(i, _last_error(lib))
                    if bar is not None and (i + 1) % every == 0:
                        bar(i + 1, n)
                k += m
                bad = record.read(lib, self.observer, k)
                if bad is not None:
                    unstable_at, ref, value = bad
                    status, failed_at = "unstable", grid.t(unstable_at)
                    what = "non-finite" if not math.isfinite(value) else "out of its range"
                    if ref in self.checked.limits:
                        what += f" [{self.checked.limits[ref][0]:g}, {self.checked.limits[ref][1]:g}]"
                    message = f"unstable run: {ref} = {value:.6g} is {what} at t = {failed_at:.6g} s"
                    k = unstable_at - 1
                    break
        except _StepFailed as exc:
            status, failed_at = "failed", start + exc.k * step
            message = f"libcosim: step at t = {failed_at:.6g} s failed: {exc.detail}"
            k = exc.k  # steps completed before the failing one
            record.read(lib, self.observer, k)
        except KeyboardInterrupt:
            status, failed_at = "interrupted", start + k * step
            message = f"interrupted at t = {failed_at:.6g} s"
        finally:
            if bar is not None:
                bar(-1, n)
        n_rows = (unstable_at if unstable_at is not None else k) // self.checked.stride + 1
        return record.result(n_rows, status, message, failed_at, k, _time.perf_counter() - wall0)


def simulate_libcosim(system: System, options: RunOptions) -> RunResult:
    """Run `system` in libcosim under `options` (see `check` for what it refuses); the same `RunResult`
    as our master. libcosim routes FMU messages to its own log (level WARNING): `RunResult.log` is empty."""
    checked = check(system, options)
    wall0 = _time.perf_counter()
    try:
        run = _Run(checked)
    except _Refused as exc:
        return RunResult(time=np.zeros(0), columns={}, status="failed", message=str(exc),
                         error=SimulationError(str(exc)))
    try:
        return run.simulate(options.progress, wall0)
    finally:
        run.close()


def _last_error(lib: ctypes.CDLL) -> str:
    msg = lib.cosim_last_error_message()
    return msg.decode("utf-8", "replace") if msg else "no message"


class LibcosimEngine:
    name = "libcosim"
    capabilities = Capabilities(algorithms=("jacobi",))

    def simulate(self, system: System, options: RunOptions) -> RunResult:
        return simulate_libcosim(system, options)
