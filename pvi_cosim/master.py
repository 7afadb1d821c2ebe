"""The fixed-step co-simulation master: `simulate(system, ...)` is the one entry point.

Shape (after OSP libcosim): an *algorithm* decides how a macro step is taken (`sampled`, a
Gauss-Seidel sweep in a given order, or `jacobi`), *manipulators* inject external signals into FMU
inputs, *observers* record or check what the FMUs output. `simulate` wires them together, checks
every FMI status, and always returns what it computed: a failure, an interrupt or an unstable run
ends the loop but keeps the rows recorded so far (`RunResult.status` says why it ended).

Timing conventions (documented in docs/master.md):
- communication points t_k = start + k*step, k = 0..N;
- in `sampled` mode with the order [controller, plant], at t_k the controller reads the plant's
  outputs at t_k, steps, and the plant then advances over [t_k, t_k+1] holding the controller's new
  output: a sampled-data loop with zero-order hold and no extra delay (the dSPACE rig);
- in `jacobi` mode every FMU steps on the outputs of t_k (before anyone stepped), so a command
  computed at t_k reaches the plant one step later;
- row j of the record holds every output as it is at t = start + j*output_interval after the step
  ending there; an external signal column holds the signal at that same time.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import time as _time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from . import interrupts
from .checks import check_system, load_infos
from .errors import BadInput, PviCosimError, SimulationError
from .fmu import _WARNING, FmuInstance, RealPort
from .interrupts import SigintFlag
from .limits import run_memory_problem
from .system import System, VarRef
from .watchdog import StepWatchdog

ALGORITHMS = ("sampled", "jacobi")


@dataclass
class RunResult:
    """What a run produced. `columns` maps "component.variable" (or a signal name) to its samples."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    status: str = "ok"  # "ok", "failed", "unstable", "interrupted"
    message: str | None = None
    error: PviCosimError | None = None
    failed_at: float | None = None
    wall_time_s: float = 0.0
    steps: int = 0
    log: dict[str, list[str]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


class Observer(Protocol):
    """Called once after every macro step with the step index k (the step that ended at t)."""

    def observe(self, k: int, t: float) -> None: ...


class Unstable(SimulationError):
    """The run left the physically meaningful range or produced a non-finite value."""


# -- manipulators ----------------------------------------------------------------------------


@dataclass
class SignalFeed:
    """Writes `values[k]` into one slot of an FMU input port before each step k (`values`: an array,
    or for the C kernel a `pvi_cosim.streams.Stream`)."""

    name: str
    values: np.ndarray | Any
    port: RealPort
    index: int


# -- observers -------------------------------------------------------------------------------


class Recorder:
    """Stores selected outputs every `stride` steps into preallocated arrays (memory ~ rows x columns).

    A row is taken by copying each source port's buffer as one block (one numpy slice assignment per
    port instead of one Python item copy per variable); the columns are picked out at the end. The
    signal columns are not copied per row at all: row j holds signal[j*stride], sliced at the end.
    """

    def __init__(self, sources: list[tuple[str, RealPort, int]], signals: list[tuple[str, np.ndarray]],
                 n_steps: int, stride: int, start: float, step: float) -> None:
        self.sources = sources
        self.signals = signals
        self.stride = stride
        self.start, self.step = start, step
        rows = n_steps // stride + 1
        offsets: dict[int, int] = {}
        self._blocks: list[tuple[memoryview, int, int]] = []
        #: (ctypes buffer, offset in the row, size) per recorded port, for the C kernel
        self.block_ports: list[tuple[ctypes.Array, int, int]] = []
        width = 0
        for _, port, _ in sources:
            if id(port) not in offsets:
                offsets[id(port)] = width
                self._blocks.append((doubles(port.values)[: port.size], width, width + port.size))
                self.block_ports.append((port.values, width, port.size))
                width += port.size
        self._cols = [offsets[id(port)] + idx for _, port, idx in sources]
        self.width = width
        self.data = np.full((rows, width), np.nan)
        self._flat = memoryview(self.data.reshape(-1))
        self._rows = 0
        self._shared: ctypes.c_int64 | None = None

    @property
    def rows(self) -> int:
        """Rows recorded so far (while the C kernel runs, its counter: the watchdog reads it)."""
        return self._shared.value if self._shared is not None else self._rows

    @rows.setter
    def rows(self, n: int) -> None:
        if self._shared is not None:
            self._shared.value = n
        else:
            self._rows = n

    def share_rows(self, counter: ctypes.c_int64 | None) -> None:
        """Count rows in `counter` (the C kernel's) from now on, or again in Python with None."""
        if counter is None and self._shared is not None:
            self._rows = self._shared.value
        elif counter is not None:
            counter.value = self.rows
        self._shared = counter

    def record(self, k_end: int) -> None:
        """Record the state at communication point k_end (= rows * stride)."""
        o = self.rows * self.width
        flat = self._flat
        for view, a, b in self._blocks:
            flat[o + a: o + b] = view
        self.rows += 1

    def observe(self, k: int, t: float) -> None:
        if (k + 1) % self.stride == 0:
            self.record(k + 1)

    def result_columns(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Recorded columns as views on the record (no second copy of a long run's data; the record
        belongs to this result alone); signal columns as copies, so that a change to a result never
        reaches the caller's signals, which the next case of a scenario reuses."""
        n = self.rows
        times = self.start + np.arange(n) * self.stride * self.step
        columns = {name: self.data[:n, col] for (name, _, _), col in zip(self.sources, self._cols, strict=True)}
        for name, values in self.signals:
            if isinstance(values, np.ndarray):
                columns[name] = values[: n * self.stride: self.stride].copy()
            else:  # a stream (pvi_cosim.streams): evaluated at the recorded rows only
                columns[name] = np.asarray(values.take(np.arange(n) * self.stride), dtype=float)
        return times, columns


class RangeGuard:
    """Declares the run unstable when a watched output is non-finite or leaves its [low, high] range."""

    def __init__(self, watched: list[tuple[str, RealPort, int, float, float]]) -> None:
        self.watched = watched

    def observe(self, k: int, t: float) -> None:
        for name, port, idx, low, high in self.watched:
            value = port.values[idx]
            if not (low <= value <= high):  # also catches NaN
                what = "non-finite" if not math.isfinite(value) else f"out of range [{low:g}, {high:g}]"
                raise Unstable(f"unstable run: {name} = {value:.6g} is {what} at t = {t:.6g} s",
                               component=name.split(".")[0], time=t)


class FiniteGuard:
    """Declares the run unstable at the first non-finite output of any port."""

    def __init__(self, ports: list[tuple[str, RealPort]]) -> None:
        self.ports = [(n, p) for n, p in ports if p.size]

    def observe(self, k: int, t: float) -> None:
        for name, port in self.ports:
            if not math.isfinite(sum(port.values)):
                bad = next((port.names[i] for i in range(port.size) if not math.isfinite(port.values[i])), None)
                if bad is None:  # finite values whose sum overflowed
                    continue
                raise Unstable(f"unstable run: {name}.{bad} is non-finite at t = {t:.6g} s",
                               component=name, time=t)


# -- the master ------------------------------------------------------------------------------


def step_count(start: float, stop: float, step: float) -> int:
    """Number of communication steps; BadInput unless `step` divides [start, stop]."""
    if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)):
        raise BadInput("experiment: start, stop and step must be finite")
    if step <= 0:
        raise BadInput(f"experiment.step: must be positive, got {step:g}")
    if stop <= start:
        raise BadInput(f"experiment.stop: must be after start ({stop:g} <= {start:g})")
    n = round((stop - start) / step)
    if n < 1 or abs(n * step - (stop - start)) > 1e-9 * max(1.0, abs(stop - start)):
        raise BadInput(f"experiment.step: {step:g} s does not divide [{start:g}, {stop:g}] into whole steps")
    return n


def simulate(
    system: System,
    *,
    start: float = 0.0,
    stop: float,
    step: float = 1e-3,
    algorithm: str = "sampled",
    signals: dict[str, np.ndarray] | None = None,
    record: Sequence[VarRef | str] = (),
    output_interval: float | None = None,
    limits: dict[str, tuple[float, float]] | None = None,
    progress: bool | Callable[[int, int], None] = False,
    logging_on: bool = True,
    observers: Iterable[Observer] = (),
    step_timeout: float | None = None,
    on_timeout: Callable[[RunResult], None] | None = None,
    kernel: bool = True,
) -> RunResult:
    """Run `system` from `start` to `stop` with fixed communication step `step` [s].

    `signals` maps each name in `system.inputs` to its samples on the grid t_k, k = 0..N (N+1
    values). `record` lists "component.variable" outputs to keep, and every signal is kept too.
    `output_interval` must be a whole multiple of `step` (default: `step`). `limits` maps an output
    to its physical range; leaving it ends the run as "unstable". `progress` shows a tqdm bar on
    runs longer than two seconds (or is called as progress(done, total)).
    `step_timeout` [s] arms a watchdog (pvi_cosim.watchdog): when no macro step completes within it,
    `on_timeout` receives the rows recorded so far and the process then EXITS with code 1, because a
    call stuck inside an FMU cannot be abandoned. The first Ctrl-C (or SIGTERM) ends the run as
    "interrupted" after the step in progress.
    A signal may also be a stream (`pvi_cosim.streams`: evaluated chunk by chunk, so memory does not
    grow with the run's length). The steps run in the C kernel (`pvi_cosim.kernel`, same results
    to the bit) unless `kernel=False`, `PVI_COSIM_KERNEL=0`, custom `observers` (which must see
    every step) or a missing compiler ask for the Python loop.

    Raises BadInput for a bad system or arguments before anything is instantiated; every later
    problem ends the run and is reported in the returned `RunResult`.
    """
    if step_timeout is not None and not (math.isfinite(step_timeout) and step_timeout > 0):
        raise BadInput(f"experiment.step_timeout: must be a positive number of seconds, got {step_timeout!r}")
    if algorithm not in ALGORITHMS:
        raise BadInput(f"experiment.algorithm: {algorithm!r} is not one of {', '.join(ALGORITHMS)}")
    n_steps = step_count(start, stop, step)
    stride = 1
    if output_interval is not None:
        stride = round(output_interval / step)
        if stride < 1 or abs(stride * step - output_interval) > 1e-9 * output_interval:
            raise BadInput(f"record.interval: {output_interval:g} s is not a whole multiple of the step {step:g} s")
    problem = run_memory_problem(n_steps, stride, len(record) + len(signals or {}), False)
    if problem:
        raise BadInput(f"record: {problem}")
    signals = dict(signals or {})
    for name in system.inputs:
        if name not in signals:
            raise BadInput(f"inputs.{name}: no signal of that name is defined by the disturbances")
        if len(signals[name]) != n_steps + 1:
            raise BadInput(f"signal {name}: {len(signals[name])} samples for {n_steps + 1} grid points")
    record_refs = [r if isinstance(r, VarRef) else VarRef.parse(r) for r in record]
    infos = load_infos(system)
    check_system(system, infos)
    for ref in record_refs:
        if ref.component not in infos:
            raise BadInput(f"record.variables: no component named {ref.component!r}")
        infos[ref.component].variable(ref.variable)
    limit_refs = {VarRef.parse(k): v for k, v in (limits or {}).items()}
    for ref in limit_refs:
        if ref.component not in infos:
            raise BadInput(f"limits: no component named {ref.component!r}")
        infos[ref.component].variable(ref.variable)

    order = system.order or [c.name for c in system.components]
    observers = list(observers)
    step_kernel = None
    if kernel and not observers:
        from .kernel import library

        step_kernel = library()
    wall0 = _time.perf_counter()
    with contextlib.ExitStack() as stack:
        inst: dict[str, FmuInstance] = {}
        result_stub = RunResult(time=np.zeros(0), columns={})
        phase = _Phase()
        if step_timeout is not None:  # armed first: fmi2Instantiate runs the FMU's own code too
            stack.enter_context(_watchdog(step_timeout, on_timeout, phase, inst, order, start, step))
        # A signal only sets the flag (checked between steps), except a second one inside FMU calls.
        sigint = stack.enter_context(interrupts.region("defer"))
        try:
            with interrupts.region("breakable"):
                for comp in system.components:
                    phase.what, phase.component = "fmi2Instantiate", comp.name
                    inst[comp.name] = stack.enter_context(
                        FmuInstance(infos[comp.name], comp.name, logging_on=logging_on))
        except SimulationError as exc:
            result_stub.status, result_stub.message, result_stub.error = "failed", str(exc), exc
            return result_stub
        except KeyboardInterrupt:
            result_stub.status, result_stub.message = "interrupted", f"interrupted{sigint.by} while instantiating"
            return result_stub

        # Ports: per component, the inputs we write and the outputs we read every step.
        in_names: dict[str, list[str]] = {c: [] for c in inst}
        out_names: dict[str, list[str]] = {c: [] for c in inst}
        for conn in system.connections:
            _add(in_names[conn.target.component], conn.target.variable)
            _add(out_names[conn.source.component], conn.source.variable)
        for refs in system.inputs.values():
            for ref in refs:
                _add(in_names[ref.component], ref.variable)
        for ref in [*record_refs, *limit_refs]:
            _add(out_names[ref.component], ref.variable)
        in_port = {c: inst[c].port(in_names[c]) for c in inst}
        out_port = {c: inst[c].port(out_names[c]) for c in inst}

        def slot(ports: dict[str, RealPort], ref: VarRef) -> tuple[RealPort, int]:
            p = ports[ref.component]
            return p, p.names.index(ref.variable)

        # Copy plan per destination component: (dst values, dst index, src values, src index).
        copies: dict[str, list[tuple[object, int, object, int]]] = {c: [] for c in inst}
        for conn in system.connections:
            dp, di = slot(in_port, conn.target)
            sp, si = slot(out_port, conn.source)
            copies[conn.target.component].append((dp.values, di, sp.values, si))
        feeds: dict[str, list[SignalFeed]] = {c: [] for c in inst}
        for name, refs in system.inputs.items():
            # The kernel evaluates a stream chunk by chunk; the Python loop reads arrays.
            values = signals[name] if step_kernel is not None and _is_stream(signals[name]) \
                else np.ascontiguousarray(signals[name], dtype=float)
            for ref in refs:
                p, i = slot(in_port, ref)
                feeds[ref.component].append(SignalFeed(name, values, p, i))

        recorder = Recorder([(str(r), *slot(out_port, r)) for r in record_refs],
                            [(n, v if _is_stream(v) else np.asarray(v, dtype=float)) for n, v in signals.items()],
                            n_steps, stride, start, step)
        guards: list[Observer] = [FiniteGuard([(c, out_port[c]) for c in order])]
        if limit_refs:
            guards.append(RangeGuard([(str(r), *slot(out_port, r), lo, hi)
                                      for r, (lo, hi) in limit_refs.items()]))
        phase.recorder = recorder
        # After the recorder and the guards (which the loop runs inline), in this order.
        extra_observers: list[Observer] = [*observers, _InterruptCheck(sigint)]
        if phase.watchdog is not None:
            extra_observers.append(phase.watchdog)

        status, message, error, failed_at = "ok", None, None, None
        done = 0
        progress_at = [0]  # steps completed when the loop raised (failure, instability, Ctrl-C)
        bar = _progress_bar(progress, n_steps)
        try:
            with interrupts.region("breakable"):
                params = {c.name: c.parameters for c in system.components}
                for c in order:
                    phase.what, phase.component = "initialization", c
                    inst[c].initialize(start, stop, params[c])
                phase.what, phase.component = "stepping", None
                for c in order:
                    inst[c].get_real(out_port[c])
                recorder.record(0)
                from . import kernel as _kernel

                if step_kernel is not None and _kernel.usable(inst):
                    done = _kernel.run(step_kernel, algorithm, order, inst, in_port, out_port, copies, feeds, recorder,
                                       guards, sigint, phase.watchdog, phase, bar, start, step, n_steps, progress_at)
                else:
                    done = _run_loop(algorithm, order, inst, in_port, out_port, copies, feeds, recorder, guards,
                                     extra_observers, bar, start, step, n_steps, progress_at)
        except Unstable as exc:
            done = progress_at[0]
            status, message, error, failed_at = "unstable", str(exc), exc, exc.time
        except SimulationError as exc:
            done = progress_at[0]
            status, message, error, failed_at = "failed", str(exc), exc, exc.time
            if sigint.set:
                # A second Ctrl-C raised inside an FMU's own Python code comes back as an FMI error.
                status, message = "interrupted", f"interrupted{sigint.by} at t = {start + done * step:.6g} s ({exc})"
        except KeyboardInterrupt:
            done = progress_at[0]
            failed_at = start + done * step
            status, message = "interrupted", f"interrupted{sigint.by} at t = {failed_at:.6g} s"
        finally:
            if bar is not None:
                bar(-1, n_steps)
        times, columns = recorder.result_columns()
        return RunResult(time=times, columns=columns, status=status, message=message, error=error,
                         failed_at=failed_at, wall_time_s=_time.perf_counter() - wall0, steps=done,
                         log={c: list(i.log) for c, i in inst.items()})


class _InterruptCheck:
    """Ends the run between steps after a (deferred) Ctrl-C."""

    def __init__(self, flag: SigintFlag) -> None:
        self.flag = flag

    def observe(self, k: int, t: float) -> None:
        if self.flag.set:
            raise KeyboardInterrupt


class _Phase:
    """What the run is doing, for the watchdog's message: instantiating or initializing a component,
    or stepping (then `FmuInstance.in_step` tells which FMU is inside doStep)."""

    def __init__(self) -> None:
        self.what = "set-up"
        self.component: str | None = None
        self.recorder: Recorder | None = None
        self.watchdog: StepWatchdog | None = None
        #: while the C kernel runs: which component is inside doStep (its counter replaces in_step)
        self.in_step: Callable[[], str | None] | None = None


def _watchdog(timeout: float, on_timeout: Callable[[RunResult], None] | None, phase: _Phase,
              inst: dict[str, FmuInstance], order: list[str], start: float, step: float) -> StepWatchdog:
    def where() -> tuple[str | None, float]:
        if phase.what != "stepping":
            return phase.component, start
        if phase.in_step is not None:
            return phase.in_step(), start + (wd.beat + 1) * step
        stuck = [c for c in order if c in inst and inst[c].in_step]
        return (stuck[0] if stuck else None), start + (wd.beat + 1) * step

    def describe() -> str:
        comp, t = where()
        limit = f"within the step timeout of {timeout:g} s"
        if comp is None:
            return f"the step from t = {t:.6g} s did not complete {limit}"
        call = f"fmi2DoStep({t:.6g}, {step:.6g})" if phase.what == "stepping" else phase.what
        log = inst[comp].log_tail() if comp in inst else ""
        return (f"{comp}: {call} did not return {limit} at t = {t:.6g} s"
                f"{'; FMU log: ' + log if log else ' (the FMU logged nothing yet)'}")

    def hook(message: str) -> None:
        # The process exits next without unwinding the stuck call: remove the extracted FMUs here.
        for i in list(inst.values()):
            i.remove_files()
        if on_timeout is None:
            return
        comp, t = where()
        times, columns = phase.recorder.result_columns() if phase.recorder else (np.zeros(0), {})
        on_timeout(RunResult(time=times, columns=columns, status="failed", message=message,
                             error=SimulationError(message, component=comp, time=t), failed_at=t,
                             steps=wd.beat + 1, log={c: list(i.log) for c, i in inst.items()}))

    wd = StepWatchdog(timeout, describe, hook)
    phase.watchdog = wd
    return wd


def _is_stream(values: object) -> bool:
    """A signal evaluated on demand (`pvi_cosim.streams.Stream`), not an array of samples."""
    return not isinstance(values, np.ndarray) and hasattr(values, "chunk") and hasattr(values, "take")


def _add(names: list[str], name: str) -> None:
    if name not in names:
        names.append(name)


def _run_loop(algorithm: str, order: list[str], inst: dict[str, FmuInstance], in_port: dict[str, RealPort],
              out_port: dict[str, RealPort], copies: dict[str, list], feeds: dict[str, list[SignalFeed]],
              recorder: Recorder, guards: list[Observer], observers: list[Observer],
              bar: Callable[[int, int], None] | None, start: float, step: float, n_steps: int,
              at: list[int]) -> int:
    """Take the n_steps macro steps; returns n_steps. On an exception `at[0]` is the number of steps
    completed (a step whose FMU calls all returned counts, even if an observer raised after it).

    Everything a step needs is bound to locals first: the C functions with their ready argument
    tuples (`RealPort.call_args`), the copy plan, the signals as memoryviews (item reads give Python
    floats without numpy's per-item boxing), and one `c_double` for t whose value is updated. The
    guards' own `observe` runs only when the cheap check here fails, to raise the same message.
    """
    # Element access through memoryviews of the ctypes buffers: about 4x cheaper than ctypes' own
    # item access (a sum over both output ports: 0.2 instead of 1.1 us).
    h = ctypes.c_double(step)
    tt = ctypes.c_double(start)
    true = ctypes.c_int(1)
    plan = []
    for c in order:
        fmu = inst[c]
        ip, op = in_port[c], out_port[c]
        feed = [(memoryview(np.ascontiguousarray(f.values, dtype=float)), doubles(f.port.values), f.index)
                for f in feeds[c]]
        cps = [(doubles(dst), di, doubles(src), si) for dst, di, src, si in copies[c]]
        plan.append((cps, feed, fmu._set_real, ip.call_args if ip.size else None, fmu._do_step,
                     fmu._c_obj, fmu._get_real, op.call_args if op.size else None, fmu))
    finite = [doubles(p.values)[: p.size] for p in (out_port[c] for c in order) if p.size]
    finite_guard, range_guard = guards[0], (guards[1] if len(guards) > 1 else None)
    watched = [(doubles(port.values), idx, lo, hi) for _, port, idx, lo, hi in range_guard.watched] \
        if range_guard else []
    stride = recorder.stride
    record = recorder.record
    chunk = max(1, n_steps // 200)
    isfinite = math.isfinite
    sampled = algorithm == "sampled"
    left = stride
    done = 0
    def set_and_step(set_real, set_args, do_step, cobj, fmu: FmuInstance, t: float) -> None:  # noqa: ANN001
        if set_args is not None:
            status = set_real(*set_args)
            if status > _WARNING:
                fmu.time = t
                raise fmu._fail("fmi2SetReal", status)
        fmu.in_step = True  # the step watchdog names the FMU that does not return
        status = do_step(cobj, tt, h, true)
        fmu.in_step = False
        if status > _WARNING:
            fmu.time = t
            raise fmu._fail(f"fmi2DoStep({t:.6g}, {step:.6g})", status)

    try:  # the steps completed when something raised are kept in at[0]
        for k in range(n_steps):
            t = start + k * step
            tt.value = t
            if sampled:
                # Gauss-Seidel: each FMU reads what the FMUs before it in `order` have just produced.
                for cps, feed, set_real, set_args, do_step, cobj, get_real, get_args, fmu in plan:
                    for dst, di, src, si in cps:
                        dst[di] = src[si]
                    for values, dst, di in feed:
                        dst[di] = values[k]
                    set_and_step(set_real, set_args, do_step, cobj, fmu, t)
                    if get_args is not None:
                        status = get_real(*get_args)
                        if status > _WARNING:
                            fmu.time = t + step
                            raise fmu._fail("fmi2GetReal", status)
            else:
                # Jacobi: all inputs come from the outputs at t_k, before any FMU has stepped.
                for cps, feed, *_ in plan:
                    for dst, di, src, si in cps:
                        dst[di] = src[si]
                    for values, dst, di in feed:
                        dst[di] = values[k]
                for _c, _f, set_real, set_args, do_step, cobj, _g, _a, fmu in plan:
                    set_and_step(set_real, set_args, do_step, cobj, fmu, t)
                for *_, get_real, get_args, fmu in plan:
                    if get_args is not None:
                        status = get_real(*get_args)
                        if status > _WARNING:
                            fmu.time = t + step
                            raise fmu._fail("fmi2GetReal", status)
            done = k + 1
            # Observers, in the order recorder, finite guard, range guard, the caller's.
            left -= 1
            if left == 0:
                left = stride
                record(k + 1)
            total = 0.0
            for values in finite:
                total += sum(values)
            if not isfinite(total):
                finite_guard.observe(k, t + step)
            for values, idx, lo, hi in watched:
                if not (lo <= values[idx] <= hi):
                    range_guard.observe(k, t + step)  # type: ignore[union-attr]
            for obs in observers:
                obs.observe(k, t + step)
            if bar is not None and (k + 1) % chunk == 0:
                bar(k + 1, n_steps)
    except BaseException:
        at[0] = done
        raise
    for fmu in inst.values():
        fmu.time = start + n_steps * step
    return n_steps


def doubles(buf: ctypes.Array) -> memoryview:
    """A 1-D memoryview of doubles on a ctypes double array (same memory)."""
    return memoryview(buf).cast("B").cast("d")


def _progress_bar(progress: bool | Callable[[int, int], None], total: int) -> Callable[[int, int], None] | None:
    if callable(progress):
        return progress
    if not progress:
        return None
    from tqdm import tqdm

    bar = tqdm(total=total, unit="step", unit_scale=True, delay=2.0, leave=False, dynamic_ncols=True)
    done = [0]

    def update(k: int, n: int) -> None:
        if k < 0:
            bar.close()
            return
        bar.update(k - done[0])
        done[0] = k

    return update
