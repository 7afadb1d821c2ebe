"""Guards: observers that end a run as "unstable" (a non-finite output, an output out of its range)
or as "interrupted" (a deferred Ctrl-C or SIGTERM)."""

from __future__ import annotations

import math

from pvi_cosim.core.errors import SimulationError
from pvi_cosim.core.interrupts import SigintFlag
from pvi_cosim.fmi.fmu import RealPort


class Unstable(SimulationError):
    """The run left the physically meaningful range or produced a non-finite value."""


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


class InterruptCheck:
    """Ends the run between steps after a (deferred) Ctrl-C."""

    def __init__(self, flag: SigintFlag) -> None:
        self.flag = flag

    def observe(self, k: int, t: float) -> None:
        if self.flag.set:
            raise KeyboardInterrupt
