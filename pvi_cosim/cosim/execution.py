"""`Execution`: a co-simulation that can be built, initialized and stepped (after OSP libcosim's
`cosim::execution`): add units, connect them, `initialize()`, then `step()`, `simulate_until(t)` or
`run()`, with observers told of its lifecycle and read access to every variable.

One base step is: the manipulators (the signals' samples, written by the algorithm's INPUTS
actions), the algorithm's schedule (`algorithms.py`), then the observers — the recorder and the
guards inside the executor, the interrupt check and the watchdog, then the caller's observers.
The executor is the C kernel for Real-only FMI 2.0 systems of units with the C fast path, the
Real-only Python loop when the kernel cannot be had, the typed loop otherwise; all three take the
same schedule. Every failure ends the execution and keeps what it computed (`result()`).

A caller's observer never switches the kernel off: the kernel returns to Python at the steps
where an observer wants to be told (its `every`, default every step), so an observer that looks at
every 100th step costs one return per 100 steps.
"""

from __future__ import annotations

import contextlib
import time as _time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core import interrupts
from pvi_cosim.core.errors import BadInput, FinishedEarly, SimulationError
from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim import case_files, exit_guard, isolation
from pvi_cosim.cosim import kernel as _kernel
from pvi_cosim.cosim.kernel.typed import TypedKernelLoop, TypedKernelPlan, Unsupported
from pvi_cosim.cosim.loop import RealLoop
from pvi_cosim.cosim.observers import lifecycle
from pvi_cosim.cosim.observers.guards import InterruptCheck, Unstable
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.cosim.plan import StepPlan, build_plan
from pvi_cosim.cosim.progress import progress_bar
from pvi_cosim.cosim.typed_loop import TypedLoop, get_outputs
from pvi_cosim.cosim.typed_plan import TypedPlan, build_typed_plan, needs_typed
from pvi_cosim.cosim.unit import Port, Unit, make_unit
from pvi_cosim.cosim.validate import Checked, validate
from pvi_cosim.cosim.watchdog import StepWatchdog

__all__ = ["Execution"]


class Execution:
    """A co-simulation of `system` under `options`; a context manager that frees its units.

    Build it from a `System` or piece by piece (`add_unit`, `connect`, `add_signal`,
    `add_observer`), then `initialize()` (validate, instantiate, initialize, record t_0), then
    advance it (`step`, `simulate_until`, `run`) and read it (`time`, `value`, `result`). `status`
    is "new", "initialized", then how it ended: "ok" (at the stop time), "finished_early" (a unit
    ended the simulation, or `stop()`), "failed", "unstable" or "interrupted".
    """

    def __init__(self, system: System | None = None, options: RunOptions | None = None) -> None:
        if options is None:
            raise BadInput("Execution: options (RunOptions with at least stop=) are required")
        self.system = system if system is not None else System([], [], {})
        self.options = options
        self._signals: dict[str, Any] = dict(options.signals)
        self._observers = [lifecycle(o) for o in options.observers]
        self.status = "new"
        self.message: str | None = None
        self._error: Exception | None = None
        self._failed_at: float | None = None
        self._stack = contextlib.ExitStack()
        self._units: dict[str, Unit] = {}
        self._probes: dict[VarRef, Port] = {}
        self._plan: StepPlan | TypedPlan | None = None
        self._loop: Any = None
        self._bar: Callable[[int, int], None] | None = None
        self._wall0 = _time.perf_counter()
        self.checked: Checked | None = None
        self._phase: _Phase | None = None

    # -- building --------------------------------------------------------------------------------

    def add_unit(self, name: str, fmu: Path | str, parameters: dict[str, Any] | None = None, *,
                 step: float | None = None) -> None:
        """Add a component: `fmu` run as `name`, with its parameters and its own step [s] (multi-rate)."""
        self._building("add_unit")
        self.system.components.append(Component(name, Path(fmu), dict(parameters or {}), step))

    def connect(self, source: str, target: str, *, convert: str | None = None, scale: float | None = None) -> None:
        """Connect the output `source` ("component.variable") to the input `target`."""
        self._building("connect")
        self.system.connections.append(Connection(VarRef.parse(source), VarRef.parse(target), convert, scale))

    def add_signal(self, name: str, values: Any, targets: list[str]) -> None:
        """An external signal (N + 1 samples on the grid) driving the inputs `targets`."""
        self._building("add_signal")
        self.system.inputs[name] = [VarRef.parse(t) for t in targets]
        self._signals[name] = values

    def add_observer(self, observer: Any) -> None:
        """A lifecycle observer (started / stepped / finished, `observers.ExecutionObserver`) or a
        plain one with `observe(k, t)`."""
        self._building("add_observer")
        self._observers.append(lifecycle(observer))

    def _building(self, what: str) -> None:
        if self.status != "new":
            raise BadInput(f"Execution.{what}: the execution is already initialized")

    # -- running ---------------------------------------------------------------------------------

    def initialize(self) -> None:
        """Validate (BadInput before anything is instantiated), instantiate and initialize the units,
        read their outputs and record the first row. A failure ends the execution (see `status`)."""
        self._building("initialize")
        self._wall0 = _time.perf_counter()
        checked = validate(self.system, self.options, self._signals, self.options.record)
        self.checked = checked
        grid, stack = checked.grid, self._stack
        phase = self._phase = _Phase()
        stack.enter_context(exit_guard.armed())  # an FMU's exit(0) must not end the process with 0
        if checked.spec.step_timeout is not None:  # armed first: fmi2Instantiate runs the FMU's own code too
            stack.enter_context(_watchdog(checked.spec.step_timeout, self.options.on_timeout, phase, self._units,
                                          checked.order, grid.start, grid.step))
        # A signal only sets the flag (checked between steps), except a second one inside FMU calls
        # (pvi_cosim.core.interrupts): the rows so far always come back.
        sigint = self._sigint = stack.enter_context(interrupts.region("defer"))
        self.status = "initialized"
        try:
            with interrupts.region("breakable"), isolation.call_timeout(checked.spec.step_timeout):
                for comp in checked.system.components:
                    phase.what, phase.component = f"fmi{checked.infos[comp.name].version[0]}Instantiate", comp.name
                    unit = make_unit(checked.infos[comp.name], comp, checked.logging(comp.name))
                    self._units[comp.name] = unit
                    stack.callback(unit.close)
        except SimulationError as exc:
            return self._end("failed", str(exc), exc)
        except KeyboardInterrupt:
            return self._end("interrupted", f"interrupted{sigint.by} while instantiating")
        inst = self._units
        typed = needs_typed(checked) or not all(getattr(u, "fast", None) is not None for u in inst.values())
        step_kernel = _kernel.library() if self.options.kernel else None
        plan: StepPlan | TypedPlan = build_typed_plan(checked, inst) if typed else \
            build_plan(checked, inst, streams=step_kernel is not None)  # type: ignore[arg-type]
        layout = _typed_layout(plan, checked, sigint, phase) if typed and step_kernel is not None else None
        self._plan = plan
        phase.recorder = plan.recorder  # type: ignore[assignment]
        if hasattr(plan.recorder, "close"):
            stack.callback(plan.recorder.close)  # before the units are freed (the stack unwinds in reverse)
        # After the recorder and the guards (which the loops run inline), in this order.
        internal: list[Any] = [InterruptCheck(sigint)]
        if phase.watchdog is not None:
            internal.append(phase.watchdog)
        self._bar = progress_bar(self.options.progress, grid.n_steps)
        try:
            with interrupts.region("breakable"):
                for c in checked.order:
                    phase.what, phase.component = "initialization", c
                    inst[c].initialize(grid.start, checked.spec.stop, checked.system.component(c).parameters,
                                       inputs=checked.start_inputs(c), tolerance=checked.tolerance(c))
                phase.what, phase.component = "stepping", None
                for c in checked.order:
                    if isinstance(plan, TypedPlan):
                        get_outputs(inst[c], plan.out_port[c], grid.start)
                    else:
                        inst[c].get_real(plan.out_port[c])  # type: ignore[attr-defined]
                plan.recorder.record(0)
        except SimulationError as exc:
            return self._end("failed", str(exc), exc, at=exc.time)
        except KeyboardInterrupt:
            return self._end("interrupted", f"interrupted{sigint.by} at t = {grid.start:.6g} s", at=grid.start)
        if isinstance(plan, TypedPlan) and layout is not None:
            self._loop = TypedKernelLoop(step_kernel, layout, plan, sigint, phase.watchdog, phase,
                                         _kernel.keeps_gil(inst))
        elif isinstance(plan, TypedPlan):
            self._loop = TypedLoop(plan, internal)
        elif step_kernel is not None and _kernel.usable(inst):
            self._loop = _kernel.KernelLoop(step_kernel, plan, sigint, phase.watchdog, phase)
        else:
            self._loop = RealLoop(plan, internal)
        for obs in self._observers:
            obs.started(self)

    @property
    def k(self) -> int:
        """Base steps completed."""
        return self._loop.k if self._loop is not None else 0

    @property
    def time(self) -> float:
        """The current time (t_k after k base steps)."""
        grid = self.checked.grid if self.checked else None
        return grid.t(self.k) if grid else self.options.start

    @property
    def running(self) -> bool:
        return self.status == "initialized" and self._loop is not None

    def step(self) -> bool:
        """One base step; True while the execution can go on."""
        return self._advance_to(self.k + 1)

    def simulate_until(self, t: float) -> bool:
        """Advance to the last communication point at or before `t` (and at most the stop time);
        True while the execution can go on."""
        if self.status == "new":
            self.initialize()
        grid = self.checked.grid if self.checked else None
        if grid is None:
            return False
        k = min(grid.n_steps, int(np.floor((t - grid.start) / grid.step + 1e-9)))
        return self._advance_to(k)

    def run(self) -> RunResult:
        """Initialize if needed, run to the stop time, free the units; the result."""
        try:
            if self.status == "new":
                self.initialize()
            if self.running and self.checked is not None:
                self._advance_to(self.checked.grid.n_steps)
            result = self.result()
            # The caller's files before fmi2Terminate/FreeInstance (case_files): a crash or a hang in
            # them, which close() runs next, loses no row; the watchdog then names the call.
            phase = self._phase
            if phase is not None:
                phase.what, phase.result = "ending", result
            delivered = case_files.deliver(result)
            if phase is not None:
                phase.delivered = delivered
            return result
        finally:
            self.close()

    def stop(self) -> None:
        """End the execution at the current step (from an observer, say): "finished_early"."""
        if self.running:
            self._end("finished_early", f"stopped at t = {self.time:.6g} s (Execution.stop)", at=self.time)

    def _advance_to(self, k_target: int) -> bool:
        if not self.running or self.checked is None:
            return False
        grid, loop, bar = self.checked.grid, self._loop, self._bar
        n = grid.n_steps
        k_target = min(k_target, n)
        mark = max(1, n // 200)
        sigint = self._sigint
        try:
            with interrupts.region("breakable"):
                while loop.k < k_target:
                    k = loop.k
                    stop = k_target
                    if bar is not None:
                        stop = min(stop, (k // mark + 1) * mark)
                    for obs in self._observers:
                        stop = min(stop, (k // obs.every + 1) * obs.every)
                    loop.advance(stop)
                    if loop.k == k:  # an executor that returns without a step would spin here forever
                        raise RuntimeError(f"{type(loop).__name__} made no progress at step {k}")
                    k = loop.k
                    for obs in self._observers:
                        if k % obs.every == 0:
                            obs.stepped(k - 1, grid.t(k))
                            if not self.running:
                                return False
                    if bar is not None and k % mark == 0:
                        bar(k, n)
        except Unstable as exc:
            return self._end("unstable", str(exc), exc, at=exc.time)
        except FinishedEarly as exc:
            return self._end("finished_early", str(exc), exc, at=exc.time)
        except SimulationError as exc:
            if sigint.set:
                # A second Ctrl-C raised inside an FMU's own Python code comes back as an FMI error.
                return self._end("interrupted", f"interrupted{sigint.by} at t = {grid.t(loop.k):.6g} s ({exc})",
                                 exc, at=exc.time)
            return self._end("failed", str(exc), exc, at=exc.time)
        except KeyboardInterrupt:
            t = grid.t(loop.k)
            return self._end("interrupted", f"interrupted{sigint.by} at t = {t:.6g} s", at=t)
        if loop.k == n:
            for unit in self._units.values():
                unit.time = grid.stop
            self._end("ok", None)
        return self.running

    def _end(self, status: str, message: str | None, error: Exception | None = None,
             at: float | None = None) -> bool:
        self.status, self.message, self._error, self._failed_at = status, message, error, at
        if self._loop is not None:
            self._loop.close()
        if self._bar is not None:
            self._bar(-1, self.checked.grid.n_steps if self.checked else 0)
            self._bar = None
        for obs in self._observers:
            obs.finished(status)
        return False

    # -- reading ---------------------------------------------------------------------------------

    def value(self, ref: str | VarRef) -> Any:
        """The current value of any variable of a unit ("component.variable"), read from the unit (an
        array's as a list)."""
        r = ref if isinstance(ref, VarRef) else VarRef.parse(ref)
        if r.component not in self._units:
            raise BadInput(f"{r}: no unit named {r.component!r} (units: {', '.join(self._units) or 'none yet'})")
        unit = self._units[r.component]
        port = self._probes.get(r)
        if port is None:
            port = self._probes[r] = unit.typed_port([r.variable])
        bad = port.get()
        if bad is not None:
            raise unit.fail(bad[0], bad[1])
        view, i, _ = port.slot(r.variable)
        width = port.width(r.variable)
        return view[i] if width == 1 and not unit.info.variable(r.variable).array else list(view[i:i + width])

    @property
    def units(self) -> dict[str, Unit]:
        return dict(self._units)

    def result(self) -> RunResult:
        """What the execution computed so far (the rows recorded up to now)."""
        status = "ok" if self.status in ("initialized", "new") else self.status
        log = {c: list(u.log) for c, u in self._units.items()}
        wall = _time.perf_counter() - self._wall0
        if self._plan is None:
            return RunResult(time=np.zeros(0), columns={}, status=status, message=self.message,
                             error=self._error, failed_at=self._failed_at, wall_time_s=wall, log=log)  # type: ignore[arg-type]
        times, columns = self._plan.recorder.result_columns()
        return RunResult(time=times, columns=columns, status=status, message=self.message,
                         error=self._error, failed_at=self._failed_at,  # type: ignore[arg-type]
                         wall_time_s=wall, steps=self.k, log=log)

    def close(self) -> None:
        """Free the units (terminate, free, remove their files); the result stays readable."""
        if self.running:
            self._end("interrupted", f"closed at t = {self.time:.6g} s before the stop time", at=self.time)
        self._stack.close()

    def __enter__(self) -> Execution:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _typed_layout(plan: TypedPlan, checked: Checked, sigint: Any, phase: _Phase) -> TypedKernelPlan | None:
    """The typed plan laid out for the C kernel, or None when only the Python typed loop can run it."""
    try:
        return TypedKernelPlan(plan, checked, sigint.raw, -1 if phase.watchdog is None else phase.watchdog.beat)
    except Unsupported:
        return None


class _Phase:
    """What the run is doing, for the watchdog's message: instantiating or initializing a component,
    or stepping (then the unit's `in_step` tells which one is inside doStep)."""

    def __init__(self) -> None:
        self.what = "set-up"
        self.component: str | None = None
        self.recorder: Any = None
        self.watchdog: StepWatchdog | None = None
        #: the result once the last step is done (then the units are terminated and freed)
        self.result: RunResult | None = None
        self.delivered = False
        #: while the C kernel runs: which component is inside doStep (its counter replaces in_step)
        self.in_step: Callable[[], str | None] | None = None


def _watchdog(timeout: float, on_timeout: Callable[[RunResult], None] | None, phase: _Phase,
              inst: dict[str, Unit], order: list[str], start: float, step: float) -> StepWatchdog:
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
        if phase.result is not None:
            calls = [(c, getattr(inst[c], "in_call", None)) for c in order if c in inst]
            calls = [(c, call) for c, call in calls if call]
            who = f"{calls[0][0]}: {calls[0][1]}" if calls else "fmi2Terminate/fmi2FreeInstance"
            kept = "written" if phase.delivered else "kept"
            return (f"{who} did not return {limit} after the last row; the case's "
                    f"{len(phase.result.time)} rows are {kept} (status {phase.result.status})")
        if comp is None:
            return f"the step from t = {t:.6g} s did not complete {limit}"
        version = inst[comp].version[0] if comp in inst else "2"
        call = f"fmi{version}DoStep({t:.6g}, {step:.6g})" if phase.what == "stepping" else phase.what
        log = inst[comp].log_tail() if comp in inst else ""
        return (f"{comp}: {call} did not return {limit} at t = {t:.6g} s"
                f"{'; FMU log: ' + log if log else ' (the FMU logged nothing yet)'}")

    def hook(message: str) -> None:
        # The process exits next without unwinding the stuck call: remove the extracted FMUs here.
        for i in list(inst.values()):
            i.remove_files()
        if on_timeout is None or phase.delivered:
            return
        if phase.result is not None:  # stuck ending a case whose rows are all there: not a failed step
            on_timeout(phase.result)
            return
        comp, t = where()
        times, columns = phase.recorder.result_columns() if phase.recorder else (np.zeros(0), {})
        on_timeout(RunResult(time=times, columns=columns, status="failed", message=message,
                             error=SimulationError(message, component=comp, time=t), failed_at=t,
                             steps=wd.beat + 1, log={c: list(i.log) for c, i in inst.items()}))

    wd = StepWatchdog(timeout, describe, hook, defer=isolation.waiting_on_server)
    phase.watchdog = wd
    return wd
