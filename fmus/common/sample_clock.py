"""When a sampled controller FMU takes a sample (standard library only; packed into each controller FMU).

With sample_period = 0 every doStep is a sample. With sample_period > 0 the controller samples
when the step's start time reaches the next instant t0 + n*sample_period (t0 = the first doStep's
time) and holds its outputs between samples; it cannot sample faster than it is called, which is
reported once as a warning.
"""

from __future__ import annotations

import math


class SampleClock:
    def __init__(self, owner: str) -> None:
        self.owner = owner
        self.t0: float | None = None  # schedule origin: the first doStep's time
        self.n_next = 0  # index of the next sample instant t0 + n*period
        self.warned_slow = False

    def due(self, t: float, h: float, period: float) -> tuple[bool, str | None]:
        """(take a sample at this doStep?, a warning to log once or None)."""
        if period <= 0.0:
            return True, None
        if self.t0 is None:
            self.t0 = t
            self.n_next = 0
        warning = None
        if h > period * (1.0 + 1e-9) and not self.warned_slow:
            self.warned_slow = True
            warning = (
                f"{self.owner}: communication step {h} > sample_period {period}: the controller "
                "samples at most once per doStep, still with L = sample_period in the law"
            )
        t_next = self.t0 + self.n_next * period
        if t < t_next - 1e-9 * max(period, abs(t_next)):
            return False, warning
        # Next instant strictly after this one (skips instants missed by a long step).
        n_now = math.floor((t - self.t0) / period + 1e-9)
        self.n_next = max(self.n_next, n_now) + 1
        return True, warning

    def get_state(self) -> dict:
        return {"t0": self.t0, "n_next": self.n_next, "warned_slow": self.warned_slow}

    def set_state(self, state: dict) -> None:
        self.t0 = state["t0"]
        self.n_next = int(state["n_next"])
        self.warned_slow = bool(state["warned_slow"])
