"""Run a `System` in OSP libcosim (libcosimpy): a second, independent master as a cross-check.

libcosim's fixed-step algorithm is Jacobi (every slave steps on the values of t_k, then the
connections are transferred), so a run here must equal `pvi_cosim.cosim.master.simulate(...,
algorithm="jacobi")` for the same FMUs. The pieces map onto libcosim's own:

- components -> `CosimLocalSlave`s; parameters -> initial values (applied before initialization);
- connections -> `connect_real_variables`;
- disturbance signals -> an override manipulator: before step k the value `signal[k]` is queued and
  libcosim applies it when step k commences, after initialization, so it is held over
  [t_k, t_k+1] exactly as our master's zero-order hold;
- recorded and limited variables -> a buffered time-series observer, read every `_CHUNK` steps
  (memory is bounded by the chunk and the record, not the run length).

The per-step value injection and the sample read-out call libcosimc's C functions with preallocated
ctypes buffers (libcosimpy's wrappers re-declare the C signature and allocate arrays on every call,
which would make libcosim look slower than it is). What libcosim cannot do here is refused with
BadInput: the `sampled` (Gauss-Seidel) algorithm, a start time other than 0, custom observers.
"""

from __future__ import annotations

import ctypes
import math
import time as _time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from pvi_cosim.core import interrupts
from pvi_cosim.core.errors import BadInput, SimulationError
from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.cosim.progress import progress_bar
from pvi_cosim.cosim.validate import Checked, RunSpec, validate
from pvi_cosim.engines.base import Capabilities
from pvi_cosim.fmi.fmu import coerce

_CHUNK = 1000  # steps between reads of the time-series observer


def _clib() -> ctypes.CDLL:
    """A private handle on libcosimc: our argtypes must not clash with libcosimpy's (it re-declares
    them per call on the shared function objects of its own CDLL)."""
    from libcosimpy._internal import libcosimc

    # CDLL (not PyDLL): a step must release the GIL, or libcosim's worker threads could not enter
    # the pythonfmu slaves' interpreter.
    lib = ctypes.CDLL(libcosimc()._name)
    lib.cosim_manipulator_slave_set_real.argtypes = [
        ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t,
        ctypes.POINTER(ctypes.c_double)]
    lib.cosim_manipulator_slave_set_real.restype = ctypes.c_int
    lib.cosim_observer_slave_get_real_samples.argtypes = [
        ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64, ctypes.c_size_t,
        ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_int64)]
    lib.cosim_observer_slave_get_real_samples.restype = ctypes.c_int64
    lib.cosim_execution_step.argtypes = [ctypes.c_void_p, ctypes.c_int64]
    lib.cosim_execution_step.restype = ctypes.c_int
    lib.cosim_last_error_message.argtypes = []
    lib.cosim_last_error_message.restype = ctypes.c_char_p
    return lib


def _ptr(obj: Any) -> int:
    return ctypes.cast(obj.ptr(), ctypes.c_void_p).value


def _exec_ptr(execution: Any) -> int:
    return ctypes.cast(execution._CosimExecution__ptr, ctypes.c_void_p).value


def simulate_libcosim(
    system: System,
    *,
    start: float = 0.0,
    stop: float,
    step: float = 1e-3,
    algorithm: str = "jacobi",
    signals: dict[str, np.ndarray] | None = None,
    record: Sequence[VarRef | str] = (),
    output_interval: float | None = None,
    limits: dict[str, tuple[float, float]] | None = None,
    progress: bool | Callable[[int, int], None] = False,
    logging_on: bool = True,
    observers: Iterable[Any] = (),
) -> RunResult:
    """Run `system` in libcosim; same arguments and result as `pvi_cosim.cosim.master.simulate`.

    `logging_on` is accepted for symmetry; libcosim routes FMU messages to its own log (level
    WARNING), so `RunResult.log` stays empty.
    """
    if algorithm != "jacobi":
        raise BadInput(f"experiment.algorithm: {algorithm!r} is not available with --engine libcosim "
                       "(its fixed-step algorithm is Jacobi); use --set experiment.algorithm=jacobi")
    if list(observers):
        raise BadInput("observers: the libcosim engine takes no custom observers")
    if start != 0.0:
        raise BadInput(f"experiment.start: the libcosim engine starts at 0 (got {start:g})")
    checked = validate(system, RunSpec(stop=stop, start=start, step=step, algorithm=algorithm,
                                       output_interval=output_interval, limits=dict(limits or {})),
                       signals, record)
    step_ns = round(step * 1e9)
    if step_ns < 1 or abs(step_ns * 1e-9 - step) > 1e-12 * step:
        raise BadInput(f"experiment.step: {step:g} s is not a whole number of nanoseconds (libcosim's time unit)")
    n_steps, stride, infos, signals = checked.grid.n_steps, checked.stride, checked.infos, checked.signals
    record_refs, limit_refs = checked.record, checked.limits
    _refuse_what_libcosim_cannot_carry(system, checked)

    try:
        from libcosimpy.CosimEnums import CosimVariableType
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimManipulator import CosimManipulator
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave
    except ImportError as exc:
        raise BadInput(f"--engine libcosim needs libcosimpy (pip install libcosimpy==0.0.6): {exc}") from None

    wall0 = _time.perf_counter()
    lib = _clib()
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_step_size(step_ns)
    keep: list[Any] = []  # libcosimpy objects free their C side when collected
    index = _add_components(execution, system, infos, lib, keep, CosimLocalSlave)
    if isinstance(index, RunResult):
        return index

    # Signals: one batched override call per (component) and step, from preallocated buffers.
    manipulator = CosimManipulator.create_override()
    keep.append(manipulator)
    execution.add_manipulator(manipulator)
    feed_plan = _feed_plan(system, signals, infos, index)

    # Observed: what is recorded, what is limited, and every connected output (checked for
    # non-finite values like our master's FiniteGuard).
    observed: list[VarRef] = []
    for ref in [*record_refs, *limit_refs, *(c.source for c in system.connections)]:
        if ref not in observed:
            observed.append(ref)
    observer = CosimObserver.create_time_series(buffer_size=_CHUNK + 2)
    keep.append(observer)
    execution.add_observer(observer)
    obs_vr = {ref: infos[ref.component].variable(ref.variable).vr for ref in observed}
    for ref in observed:
        if not observer.start_time_series(index[ref.component], obs_vr[ref], CosimVariableType.REAL):
            return _failed(f"{ref}: libcosim cannot observe it: {_last_error(lib)}")

    rows = n_steps // stride + 1
    data = np.full((rows, len(record_refs)), np.nan)
    col = {ref: j for j, ref in enumerate(record_refs)}
    sample_vals = (ctypes.c_double * (_CHUNK + 1))()
    sample_steps = (ctypes.c_int64 * (_CHUNK + 1))()
    sample_times = (ctypes.c_int64 * (_CHUNK + 1))()
    obs_ptr, exec_ptr, man_ptr = _ptr(observer), _exec_ptr(execution), _ptr(manipulator)
    set_real, do_steps, get_samples = (lib.cosim_manipulator_slave_set_real, lib.cosim_execution_step,
                                       lib.cosim_observer_slave_get_real_samples)

    def read(first: int, count: int) -> dict[VarRef, np.ndarray]:
        """Observed values of steps first .. first+count-1 (step 0 = after initialization)."""
        out = {}
        for ref in observed:
            got = get_samples(obs_ptr, index[ref.component], obs_vr[ref], first, count,
                              sample_vals, sample_steps, sample_times)
            if got != count or sample_steps[0] != first or sample_steps[count - 1] != first + count - 1:
                raise RuntimeError(f"libcosim time-series observer returned {got} samples of {ref} "
                                   f"for steps {first}..{first + count - 1}")
            out[ref] = np.frombuffer(sample_vals, dtype=float, count=count).copy()
        return out

    def store(first: int, values: dict[VarRef, np.ndarray]) -> tuple[int, VarRef, float] | None:
        """Record rows and check limits; (first unstable step, its variable, value) or None."""
        bad: tuple[int, VarRef, float] | None = None
        for ref, v in values.items():
            lo, hi = limit_refs.get(ref, (-math.inf, math.inf))
            viol = np.flatnonzero(~((v >= lo) & (v <= hi)))  # NaN fails both comparisons
            if viol.size and (bad is None or first + int(viol[0]) < bad[0]):
                bad = (first + int(viol[0]), ref, float(v[viol[0]]))
        last = first + len(next(iter(values.values()))) - 1 if values else first - 1
        if bad is not None:
            last = bad[0]
        for s in range(-(-first // stride) * stride, last + 1, stride):
            for ref, j in col.items():
                data[s // stride, j] = values[ref][s - first]
        return bad

    status, message, failed_at, k = "ok", None, None, 0
    bar = progress_bar(progress, n_steps)
    bar_every = max(1, n_steps // 200)
    unstable: tuple[int, VarRef, float] | None = None
    unstable_at: int | None = None
    flag = interrupts.flag()
    try:
        first_read = True
        while k < n_steps:
            if flag.set:  # a signal held back by the runner's region (pvi_cosim.core.interrupts)
                raise KeyboardInterrupt
            m = min(_CHUNK, n_steps - k)
            for i in range(k, k + m):
                for slave_idx, vrs, n_in, buf, table in feed_plan:
                    buf[:] = table[i]
                    if set_real(man_ptr, slave_idx, vrs, n_in, buf) != 0:
                        raise _StepFailed(i, f"override of signals on slave {slave_idx}: {_last_error(lib)}")
                if do_steps(exec_ptr, 1) != 0:
                    raise _StepFailed(i, _last_error(lib))
                if bar is not None and (i + 1) % bar_every == 0:
                    bar(i + 1, n_steps)
            if observed:
                lo = 0 if first_read else k + 1
                values = read(lo, k + m + 1 - lo)
                unstable = store(lo, values)
            first_read = False
            k += m
            if unstable is not None:
                break
        if unstable is not None:
            unstable_at, bad, value = unstable
            status, failed_at = "unstable", start + unstable_at * step
            what = "non-finite" if not math.isfinite(value) else "out of its range"
            if bad in limit_refs:
                what += f" [{limit_refs[bad][0]:g}, {limit_refs[bad][1]:g}]"
            message = f"unstable run: {bad} = {value:.6g} is {what} at t = {failed_at:.6g} s"
            k = unstable_at - 1
    except _StepFailed as exc:
        status, failed_at = "failed", start + exc.k * step
        message = f"libcosim: step at t = {failed_at:.6g} s failed: {exc.detail}"
        done = exc.k  # steps completed before the failing one
        first = 0 if k == 0 else k + 1
        if observed and done >= first:
            store(first, read(first, done + 1 - first))
        k = done
    except KeyboardInterrupt:
        status, failed_at = "interrupted", start + k * step
        message = f"interrupted at t = {failed_at:.6g} s"
    finally:
        if bar is not None:
            bar(-1, n_steps)
    n_rows = (unstable_at if unstable_at is not None else k) // stride + 1
    times = start + np.arange(n_rows) * stride * step
    columns = {str(ref): data[:n_rows, j].copy() for ref, j in col.items()}
    for name, v in signals.items():
        columns[name] = np.asarray(v, dtype=float)[: (n_rows - 1) * stride + 1: stride].copy()
    del execution, keep
    error = SimulationError(message, time=failed_at) if status in ("failed", "unstable") and message else None
    return RunResult(time=times, columns=columns, status=status, message=message, error=error,
                     failed_at=failed_at, wall_time_s=_time.perf_counter() - wall0, steps=k, log={})


def _refuse_what_libcosim_cannot_carry(system: System, checked: Checked) -> None:
    """BadInput for FMI 3.0 components, typed or converted connections, non-Real records."""
    infos = checked.infos
    for name, info in infos.items():
        if info.version != "2.0":
            raise BadInput(f"components.{name}: {info.path.name} is FMI {info.version}; --engine libcosim runs "
                           "FMI 2.0 FMUs here, our master (--engine ours) runs both")
        if checked.isolation.get(name, "in-process") != "in-process":
            raise BadInput(f"components.{name}: isolation {checked.isolation[name]}: --engine libcosim loads "
                           "FMUs in its own process; our master (--engine ours) runs them out of process")
    for i, conn in enumerate(system.connections):
        types = {infos[r.component].variable(r.variable).type for r in (conn.source, conn.target)}
        if types != {"Real"} or conn.convert is not None or conn.scale is not None:
            raise BadInput(f"connections.{i}: --engine libcosim connects Reals as they are (no other types, "
                           "convert: or scale:); our master (--engine ours) does")
    for ref in [*checked.record, *checked.limits]:
        if infos[ref.component].variable(ref.variable).type != "Real":
            raise BadInput(f"{ref}: only Real variables can be recorded or limited")


def _add_components(execution: Any, system: System, infos: dict[str, Any], lib: ctypes.CDLL, keep: list[Any],
                    slave_cls: Any) -> dict[str, int] | RunResult:
    """Load the slaves, set their parameters as initial values and connect them: the slaves' indices
    by component, or the failed RunResult when libcosim refuses one of these."""
    index: dict[str, int] = {}
    for comp in system.components:
        slave = slave_cls(fmu_path=str(comp.fmu.resolve()), instance_name=comp.name)
        keep.append(slave)
        idx = execution.add_local_slave(slave)
        if idx < 0:
            return _failed(f"{comp.name}: libcosim cannot load {comp.fmu.name}: {_last_error(lib)}")
        index[comp.name] = idx
        setters = {"Real": execution.real_initial_value, "Integer": execution.integer_initial_value,
                   "Boolean": execution.boolean_initial_value, "String": execution.string_initial_value}
        for name, value in comp.parameters.items():
            var = infos[comp.name].variable(name)
            if not setters[var.type](idx, var.vr, coerce(var, value)):
                return _failed(f"{comp.name}: libcosim refused parameter {name} = {value!r}: {_last_error(lib)}")
    for conn in system.connections:
        src = infos[conn.source.component].variable(conn.source.variable)
        dst = infos[conn.target.component].variable(conn.target.variable)
        if execution.connect_real_variables(index[conn.source.component], src.vr,
                                            index[conn.target.component], dst.vr) < 0:
            return _failed(f"connection {conn.source} -> {conn.target}: libcosim refused it: {_last_error(lib)}")
    return index


def _feed_plan(system: System, signals: dict[str, Any], infos: dict[str, Any],
               index: dict[str, int]) -> list[tuple[int, Any, int, Any, list[list[float]]]]:
    """Per slave: (index, value references, count, a value buffer, the rows of values before each step)."""
    feeds: dict[str, list[tuple[int, np.ndarray]]] = {}
    for name, refs in system.inputs.items():
        values = np.ascontiguousarray(signals[name], dtype=float)
        for ref in refs:
            feeds.setdefault(ref.component, []).append(
                (infos[ref.component].variable(ref.variable).vr, values))
    feed_plan = []
    for comp, rows in feeds.items():
        vrs = (ctypes.c_uint32 * len(rows))(*[vr for vr, _ in rows])
        buf = (ctypes.c_double * len(rows))()
        stacked = np.stack([v for _, v in rows], axis=1)  # (N+1) x inputs, row k = values before step k
        feed_plan.append((index[comp], vrs, len(rows), buf, stacked.tolist()))
    return feed_plan


class _StepFailed(Exception):
    def __init__(self, k: int, detail: str) -> None:
        super().__init__(detail)
        self.k, self.detail = k, detail


def _last_error(lib: ctypes.CDLL) -> str:
    msg = lib.cosim_last_error_message()
    return msg.decode("utf-8", "replace") if msg else "no message"


def _failed(message: str) -> RunResult:
    return RunResult(time=np.zeros(0), columns={}, status="failed", message=message,
                     error=SimulationError(message))


class LibcosimEngine:
    name = "libcosim"
    capabilities = Capabilities(algorithms=("jacobi",))

    def simulate(self, system: System, **kwargs: Any) -> RunResult:
        return simulate_libcosim(system, **kwargs)
