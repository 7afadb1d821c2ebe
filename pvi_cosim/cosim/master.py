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
import time as _time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from pvi_cosim.core import interrupts
from pvi_cosim.core.errors import SimulationError
from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.cosim import case_files, exit_guard
from pvi_cosim.cosim import kernel as _kernel
from pvi_cosim.cosim.isolation import open_unit, waiting_on_server
from pvi_cosim.cosim.loop import run_loop
from pvi_cosim.cosim.observers import Observer
from pvi_cosim.cosim.observers.guards import InterruptCheck, Unstable
from pvi_cosim.cosim.observers.recorder import Recorder
from pvi_cosim.cosim.plan import StepPlan, build_plan
from pvi_cosim.cosim.progress import progress_bar
from pvi_cosim.cosim.typed_loop import get_outputs, run_typed_loop
from pvi_cosim.cosim.typed_plan import TypedPlan, build_typed_plan, needs_typed
from pvi_cosim.cosim.validate import ALGORITHMS, Checked, RunSpec, validate
from pvi_cosim.cosim.watchdog import StepWatchdog
from pvi_cosim.fmi.fmu import FmuInstance

__all__ = ["ALGORITHMS", "RunResult", "RunSpec", "Unstable", "simulate", "execute"]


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
    logging_on: bool = False,
    observers: Iterable[Observer] = (),
    step_timeout: float | None = None,
    on_timeout: Callable[[RunResult], None] | None = None,
    kernel: bool = True,
    tolerance: float | None = None,
    fmu_logging: dict[str, Any] | None = None,
    start_inputs: bool = True,
) -> RunResult:
    """Run `system` from `start` to `stop` with fixed communication step `step` [s].

    `signals` maps each name in `system.inputs` to its samples on the grid t_k, k = 0..N (N+1
    values). `record` lists "component.variable" outputs to keep, and every signal is kept too.
    `output_interval` must be a whole multiple of `step` (default: `step`). `limits` maps an output
    to its physical range; leaving it ends the run as "unstable". `progress` shows a tqdm bar on
    runs longer than two seconds (or is called as progress(done, total)).
    `step_timeout` [s] arms a watchdog (pvi_cosim.cosim.watchdog): when no macro step completes within it,
    `on_timeout` receives the rows recorded so far and the process then EXITS with code 1, because a
    call stuck inside an FMU cannot be abandoned. The first Ctrl-C (or SIGTERM) ends the run as
    "interrupted" after the step in progress.
    `tolerance` goes to every FMU's setupExperiment / enterInitializationMode (default: each FMU's
    DefaultExperiment tolerance, else none). FMU logging is off unless `logging_on` (every FMU) or
    `fmu_logging` ({component: True or a list of categories}) switches it on.
    Inputs driven by signals get the signal at `start` before exitInitializationMode (unless
    `start_inputs=False`, which reproduces masters that set inputs only before the first step); FMI 3.0 FMUs
    and variables other than FMI 2.0 Reals run in the typed loop (`typed_loop.py`).
    A signal may also be a stream (`pvi_cosim.signals.streams`: evaluated chunk by chunk, so memory does not
    grow with the run's length). The steps run in the C kernel (`pvi_cosim.cosim.kernel`, same results
    to the bit) unless `kernel=False`, `PVI_COSIM_KERNEL=0`, custom `observers` (which must see
    every step) or a missing compiler ask for the Python loop.

    Raises BadInput for a bad system or arguments before anything is instantiated; every later
    problem ends the run and is reported in the returned `RunResult`.
    """
    logging: Any = {c.name: logging_on for c in system.components}
    logging.update(fmu_logging or {})
    spec = RunSpec(stop=stop, start=start, step=step, algorithm=algorithm, output_interval=output_interval,
                   limits=dict(limits or {}), step_timeout=step_timeout, tolerance=tolerance,
                   fmu_logging=logging, start_inputs=start_inputs)
    checked = validate(system, spec, signals, record)
    return execute(checked, progress=progress, observers=observers, on_timeout=on_timeout, kernel=kernel)


def execute(checked: Checked, *, progress: bool | Callable[[int, int], None] = False,
            observers: Iterable[Observer] = (), on_timeout: Callable[[RunResult], None] | None = None,
            kernel: bool = True) -> RunResult:
    """Instantiate, initialize and step a validated run (`validate`); always returns what it computed."""
    observers = list(observers)
    typed = needs_typed(checked)
    step_kernel = _kernel.library() if kernel and not observers and not typed else None
    grid, order = checked.grid, checked.order
    wall0 = _time.perf_counter()
    with contextlib.ExitStack() as stack:
        inst: dict[str, FmuInstance] = {}
        phase = _Phase()
        stack.enter_context(exit_guard.armed())  # an FMU's exit(0) must not end the process with 0
        if checked.spec.step_timeout is not None:  # armed first: fmi2Instantiate runs the FMU's own code too
            stack.enter_context(_watchdog(checked.spec.step_timeout, on_timeout, phase, inst, order,
                                          grid.start, grid.step))
        # A signal only sets the flag (checked between steps), except a second one inside FMU calls
        # (pvi_cosim.core.interrupts): the rows so far always come back.
        sigint = stack.enter_context(interrupts.region("defer"))
        try:
            with interrupts.region("breakable"):
                for comp in checked.system.components:
                    phase.what, phase.component = f"fmi{checked.infos[comp.name].version[0]}Instantiate", comp.name
                    inst[comp.name] = stack.enter_context(open_unit(checked, comp.name, checked.logging(comp.name)))
        except SimulationError as exc:
            return RunResult(time=np.zeros(0), columns={}, status="failed", message=str(exc), error=exc)
        except KeyboardInterrupt:
            return RunResult(time=np.zeros(0), columns={}, status="interrupted",
                             message=f"interrupted{sigint.by} while instantiating")
        plan: StepPlan | TypedPlan = build_typed_plan(checked, inst) if typed else \
            build_plan(checked, inst, streams=step_kernel is not None)
        phase.recorder = plan.recorder  # type: ignore[assignment]
        if hasattr(plan.recorder, "close"):
            stack.callback(plan.recorder.close)  # before the FMUs are freed (the stack unwinds in reverse)
        # After the recorder and the guards (which the loop runs inline), in this order.
        extra_observers: list[Observer] = [*observers, InterruptCheck(sigint)]
        if phase.watchdog is not None:
            extra_observers.append(phase.watchdog)

        status, message, error, failed_at = "ok", None, None, None
        done = 0
        progress_at = [0]  # steps completed when the loop raised (failure, instability, Ctrl-C)
        bar = progress_bar(progress, grid.n_steps)
        try:
            with interrupts.region("breakable"):
                for c in order:
                    phase.what, phase.component = "initialization", c
                    inst[c].initialize(grid.start, checked.spec.stop, checked.system.component(c).parameters,
                                       inputs=checked.start_inputs(c), tolerance=checked.tolerance(c))
                phase.what, phase.component = "stepping", None
                for c in order:
                    if isinstance(plan, TypedPlan):
                        get_outputs(inst[c], plan.out_port[c], grid.start)
                    else:
                        inst[c].get_real(plan.out_port[c])
                plan.recorder.record(0)
                if isinstance(plan, TypedPlan):
                    done = run_typed_loop(plan, extra_observers, bar, progress_at)
                elif step_kernel is not None and _kernel.usable(inst):
                    done = _kernel.run(step_kernel, plan, sigint, phase.watchdog, phase, bar, progress_at)
                else:
                    done = run_loop(plan, extra_observers, bar, progress_at)
        except Unstable as exc:
            done = progress_at[0]
            status, message, error, failed_at = "unstable", str(exc), exc, exc.time
        except SimulationError as exc:
            done = progress_at[0]
            status, message, error, failed_at = "failed", str(exc), exc, exc.time
            if sigint.set:
                # A second Ctrl-C raised inside an FMU's own Python code comes back as an FMI error.
                status, message = "interrupted", f"interrupted{sigint.by} at t = {grid.t(done):.6g} s ({exc})"
        except KeyboardInterrupt:
            done = progress_at[0]
            failed_at = grid.t(done)
            status, message = "interrupted", f"interrupted{sigint.by} at t = {failed_at:.6g} s"
        finally:
            if bar is not None:
                bar(-1, grid.n_steps)
        times, columns = plan.recorder.result_columns()
        result = RunResult(time=times, columns=columns, status=status, message=message, error=error,
                           failed_at=failed_at, wall_time_s=_time.perf_counter() - wall0, steps=done,
                           log={c: list(i.log) for c, i in inst.items()})
        # The caller's files before fmi2Terminate/FreeInstance (case_files): a crash or a hang in
        # them, which the stack runs next, loses no row; the watchdog then names the call.
        phase.what, phase.result = "ending", result
        phase.delivered = case_files.deliver(result)
        return result


class _Phase:
    """What the run is doing, for the watchdog's message: instantiating or initializing a component,
    or stepping (then `FmuInstance.in_step` tells which FMU is inside doStep)."""

    def __init__(self) -> None:
        self.what = "set-up"
        self.component: str | None = None
        self.recorder: Recorder | None = None
        self.watchdog: StepWatchdog | None = None
        #: the result once the last step is done (then the FMUs are terminated and freed)
        self.result: RunResult | None = None
        self.delivered = False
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
        if phase.result is not None:
            calls = [(c, inst[c].in_call) for c in order if c in inst and inst[c].in_call]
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

    wd = StepWatchdog(timeout, describe, hook, defer=waiting_on_server)
    phase.watchdog = wd
    return wd
