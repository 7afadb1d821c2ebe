"""The typed loop: the master's Python executor for systems with any FMI 2.0 / 3.0 variable types
(and any unit kind: it calls units only through the `pvi_cosim.cosim.unit` seam).

The same timing as `loop.py` (the algorithm's schedule, multi-rate; outputs recorded after each
step, before the next inputs are set) and the same observers, guards and failure messages; values
move through the typed ports' memoryviews, a connection's converter applied on the way.
"""

from __future__ import annotations

import math

from pvi_cosim.core.errors import FinishedEarly, SimulationError
from pvi_cosim.cosim.algorithms import INPUTS, STEP, stages
from pvi_cosim.cosim.observers import Observer
from pvi_cosim.cosim.observers.guards import Unstable
from pvi_cosim.cosim.typed_plan import TypedPlan
from pvi_cosim.cosim.unit import Port, Unit


def _inputs(fmu: Unit, copies: list, feeds: list, k: int, t: float) -> None:
    try:
        for dst, di, src, si, conv in copies:
            dst[di] = src[si] if conv is None else conv(src[si])
        for values, dst, di in feeds:
            dst[di] = values[k]
    except (ValueError, OverflowError, TypeError) as exc:  # e.g. 1e39 into a Float32 input
        raise SimulationError(f"{fmu.name}: an input value does not fit its type at t = {t:.6g} s ({exc})",
                              component=fmu.name, time=t) from None


def _set_and_step(fmu: Unit, port: Port, t: float, h: float) -> None:
    bad = port.set()
    if bad is not None:
        fmu.time = t
        raise fmu.fail(bad[0], bad[1])
    fmu.do_step(t, h)


def get_outputs(fmu: Unit, port: Port, t: float) -> None:
    """Read `port` from `fmu`; a failing call raises the instance's error at time t."""
    bad = port.get()
    if bad is not None:
        fmu.time = t
        raise fmu.fail(bad[0], bad[1])


def _check(plan: TypedPlan, t: float) -> None:
    for name, v, i in plan.finite:
        if not math.isfinite(v[i]):
            raise Unstable(f"unstable run: {name} is non-finite at t = {t:.6g} s",
                           component=name.split(".")[0], time=t)
    for name, v, i, low, high in plan.ranges:
        value = v[i]
        if not (low <= value <= high):  # also catches NaN
            what = "non-finite" if not math.isfinite(value) else f"out of range [{low:g}, {high:g}]"
            raise Unstable(f"unstable run: {name} = {value:.6g} is {what} at t = {t:.6g} s",
                           component=name.split(".")[0], time=t)


class TypedLoop:
    """Takes the plan's base steps; same contract as `loop.RealLoop` (`advance(k_end)`, `k` the
    steps completed). A unit that ends the simulation inside a completed step (FMI 3.0
    terminateSimulation) lets the step finish — the others act, the row is recorded — and the
    `FinishedEarly` is raised after it."""

    def __init__(self, plan: TypedPlan, observers: list[Observer]) -> None:
        self.plan = plan
        self.k = 0
        self.observers = observers
        units = [(plan.inst[c], plan.in_port[c], plan.out_port[c], plan.copies[c], plan.feeds[c], plan.every[c],
                  plan.grid.step * plan.every[c]) for c in plan.order]
        self.stages = [(op, [units[i] for i in idx]) for op, idx in stages(plan.schedule)]
        self.left = plan.recorder.stride

    def advance(self, k_end: int) -> None:
        plan = self.plan
        start, step = plan.grid.start, plan.grid.step
        recorder = plan.recorder
        for k in range(self.k, k_end):
            t = start + k * step
            ending: FinishedEarly | None = None
            for op, units in self.stages:
                for fmu, ip, op_port, copies, feeds, every, h in units:
                    if every != 1 and k % every:
                        continue
                    if op == INPUTS:
                        _inputs(fmu, copies, feeds, k, t)
                    elif op == STEP:
                        try:
                            _set_and_step(fmu, ip, t, h)
                        except FinishedEarly as exc:
                            if fmu.time != t + h:  # the step did not complete (FMI 2.0 discard)
                                raise
                            ending = exc
                    else:
                        get_outputs(fmu, op_port, t + h)
            self.k = k + 1
            self.left -= 1
            if self.left == 0:
                self.left = recorder.stride
                recorder.record(k + 1)
            _check(plan, t + step)
            for obs in self.observers:
                obs.observe(k, t + step)
            if ending is not None:
                raise ending

    def close(self) -> None:
        """Nothing to release."""
