"""The fixed communication grid t_k = start + k*step, k = 0..N: the one place that counts steps.

Every engine, the signal generators and the recorder take their step counts and strides from here,
so a grid that does not divide evenly is refused the same way everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import whole_steps

#: relative tolerance for "a whole number of steps": well above the rounding of (stop - start) / step
_WHOLE = 1e-9


def step_count(start: float, stop: float, step: float) -> int:
    """Number of communication steps N; BadInput unless `step` [s] divides [start, stop]."""
    if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)):
        raise BadInput("experiment: start, stop and step must be finite")
    if step <= 0:
        raise BadInput(f"experiment.step: must be positive, got {step:g}")
    if stop <= start:
        raise BadInput(f"experiment.stop: must be after start ({stop:g} <= {start:g})")
    n = whole_steps(stop - start, step, 10**15)  # no OverflowError for a step like 5e-324
    if n is None:
        raise BadInput(f"experiment.step: {step:g} s gives more steps than a run can take over [{start:g}, {stop:g}]")
    if n < 1 or abs(n * step - (stop - start)) > _WHOLE * max(1.0, abs(stop - start)):
        raise BadInput(f"experiment.step: {step:g} s does not divide [{start:g}, {stop:g}] into whole steps")
    return n


def stride(output_interval: float | None, step: float) -> int:
    """Steps per recorded row; BadInput unless `output_interval` [s] is a whole multiple of `step`."""
    if output_interval is None:
        return 1
    k = round(output_interval / step)
    if k < 1 or abs(k * step - output_interval) > _WHOLE * output_interval:
        raise BadInput(f"record.interval: {output_interval:g} s is not a whole multiple of the step {step:g} s")
    return k


@dataclass(frozen=True)
class TimeGrid:
    """start [s], step [s] and the number of steps N of a run (N + 1 communication points)."""

    start: float
    step: float
    n_steps: int

    @classmethod
    def of(cls, start: float, stop: float, step: float) -> TimeGrid:
        return cls(start, step, step_count(start, stop, step))

    @property
    def stop(self) -> float:
        return self.start + self.n_steps * self.step

    def t(self, k: int) -> float:
        """Communication point k, computed as start + k*step (never by accumulation)."""
        return self.start + k * self.step

    def points(self) -> np.ndarray:
        """All N + 1 communication points."""
        return self.start + np.arange(self.n_steps + 1) * self.step


def rate(step: float | None, grid: TimeGrid, key: str) -> int:
    """Base steps per communication step of a component whose own step is `step` [s] (None: 1);
    BadInput naming `key` unless it is a whole multiple of the base step that divides the run."""
    if step is None:
        return 1
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise BadInput(f"{key}: must be a positive number of seconds, got {step!r}")
    n = round(step / grid.step)
    if n < 1 or abs(n * grid.step - step) > _WHOLE * step:
        raise BadInput(f"{key}: {step:g} s is not a whole multiple of experiment.step ({grid.step:g} s)")
    if grid.n_steps % n:
        raise BadInput(f"{key}: {step:g} s does not divide the run [{grid.start:g}, {grid.stop:g}] into whole "
                       "steps; make experiment.stop - experiment.start a multiple of it")
    return n
