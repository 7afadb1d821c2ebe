"""The fixed-step co-simulation master: `simulate(system, ...)` and `run(system, options)` run a
system from start to stop; both are thin callers of `pvi_cosim.cosim.execution.Execution`.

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

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.cosim.execution import Execution
from pvi_cosim.cosim.observers import Observer
from pvi_cosim.cosim.observers.guards import Unstable
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.cosim.validate import ALGORITHMS, RunSpec

__all__ = ["ALGORITHMS", "RunOptions", "RunResult", "RunSpec", "Unstable", "run", "simulate"]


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
    to the bit) unless `kernel=False`, `PVI_COSIM_KERNEL=0` or a missing compiler ask for the Python
    loop; `observers` do not switch it off (`pvi_cosim.cosim.execution`).

    Raises BadInput for a bad system or arguments before anything is instantiated; every later
    problem ends the run and is reported in the returned `RunResult`.
    """
    logging: Any = {c.name: logging_on for c in system.components}
    logging.update(fmu_logging or {})
    return run(system, RunOptions(
        stop=stop, start=start, step=step, algorithm=algorithm, signals=dict(signals or {}), record=list(record),
        output_interval=output_interval, limits=dict(limits or {}), progress=progress, observers=list(observers),
        step_timeout=step_timeout, on_timeout=on_timeout, kernel=kernel, tolerance=tolerance, fmu_logging=logging,
        start_inputs=start_inputs))


def run(system: System, options: RunOptions) -> RunResult:
    """Run `system` under `options` from start to stop (`Execution(system, options).run()`)."""
    return Execution(system, options).run()
