"""`RunOptions`: everything a run of a system takes besides the system, in one typed dataclass.

`simulate`, the `Execution`, `validate` and every engine (`pvi_cosim.engines`) take this one object;
the scenario runner and `pvi-cosim simulate` build it. `dataclasses.replace(options, stop=2.0)`
derives a variant.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pvi_cosim.core.results import RunResult
    from pvi_cosim.core.system import VarRef


@dataclass(frozen=True)
class RunOptions:
    """How to run a system: the grid [s], the coupling algorithm, the signals, what to record and
    watch, and how the run is carried out."""

    stop: float
    start: float = 0.0
    #: the base communication step [s]; a component may step at a whole multiple of it (`Component.step`)
    step: float = 1e-3
    #: "sampled" (Gauss-Seidel in the order) or "jacobi" (`pvi_cosim.cosim.algorithms`)
    algorithm: str = "sampled"
    #: signal name -> its N + 1 samples on the grid (an array or a `pvi_cosim.signals.streams` stream)
    signals: dict[str, Any] = field(default_factory=dict, compare=False)
    #: "component.variable" outputs to record (every signal that drives an input is recorded too)
    record: Sequence[VarRef | str] = ()
    #: seconds between recorded rows; a whole multiple of `step` (None: every step)
    output_interval: float | None = None
    #: "component.variable" -> (low, high): leaving the range ends the run as "unstable"
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: a tqdm bar on runs longer than two seconds (True), or a callback progress(done, total)
    progress: bool | Callable[[int, int], None] = field(default=False, compare=False)
    #: observers (`pvi_cosim.cosim.observers`): lifecycle ones (started / stepped / finished) or
    #: plain ones with `observe(k, t)`
    observers: Sequence[Any] = field(default=(), compare=False)
    #: seconds a macro step may take before the watchdog ends the process (None: no watchdog)
    step_timeout: float | None = None
    #: receives the rows so far when the watchdog fires (the process then exits with 1)
    on_timeout: Callable[[RunResult], None] | None = field(default=None, compare=False)
    #: run Real-only FMI 2.0 systems in the C kernel when it can be had (same results to the bit)
    kernel: bool = True
    #: relative tolerance given to every FMU (None: each FMU's DefaultExperiment tolerance, else none)
    tolerance: float | None = None
    #: FMU logging: False (default), True, or categories; a mapping gives it per component
    fmu_logging: Any = False
    #: set the signals' values at `start` before exitInitializationMode (the standard's order); False
    #: reproduces masters that set them only before the first step (fmpy's container FMU, libcosim)
    start_inputs: bool = True
