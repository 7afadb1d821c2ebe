"""The typed loop: the master's Python executor for systems with any FMI 2.0 / 3.0 variable types.

The same timing as `loop.py` (Gauss-Seidel in `order`, or Jacobi; outputs recorded after each step,
before the next inputs are set) and the same observers, guards and failure messages; values move
through the typed ports' memoryviews, a connection's converter applied on the way.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pvi_cosim.core.errors import SimulationError
from pvi_cosim.cosim.observers import Observer
from pvi_cosim.cosim.observers.guards import Unstable
from pvi_cosim.cosim.typed_plan import TypedPlan
from pvi_cosim.fmi.fmu import FmuInstance
from pvi_cosim.fmi.typed_port import TypedPort


def _inputs(fmu: FmuInstance, copies: list, feeds: list, k: int, t: float) -> None:
    try:
        for dst, di, src, si, conv in copies:
            dst[di] = src[si] if conv is None else conv(src[si])
        for values, dst, di in feeds:
            dst[di] = values[k]
    except (ValueError, OverflowError, TypeError) as exc:  # e.g. 1e39 into a Float32 input
        raise SimulationError(f"{fmu.name}: an input value does not fit its type at t = {t:.6g} s ({exc})",
                              component=fmu.name, time=t) from None


def _set_and_step(fmu: FmuInstance, port: TypedPort, t: float, h: float) -> None:
    bad = port.set()
    if bad is not None:
        fmu.time = t
        raise fmu.fail(bad[0], bad[1])
    fmu.do_step(t, h)


def get_outputs(fmu: FmuInstance, port: TypedPort, t: float) -> None:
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


def run_typed_loop(plan: TypedPlan, observers: list[Observer], bar: Callable[[int, int], None] | None,
                   at: list[int]) -> int:
    """Take the plan's macro steps; same contract as `loop.run_loop` (returns n_steps; on an
    exception `at[0]` holds the steps completed)."""
    start, step, n_steps = plan.grid.start, plan.grid.step, plan.grid.n_steps
    steps = [(plan.inst[c], plan.in_port[c], plan.out_port[c], plan.copies[c], plan.feeds[c]) for c in plan.order]
    sampled = plan.algorithm == "sampled"
    recorder = plan.recorder
    chunk = max(1, n_steps // 200)
    left = recorder.stride
    done = 0
    try:
        for k in range(n_steps):
            t = start + k * step
            if sampled:
                for fmu, ip, op, copies, feeds in steps:
                    _inputs(fmu, copies, feeds, k, t)
                    _set_and_step(fmu, ip, t, step)
                    get_outputs(fmu, op, t + step)
            else:
                for fmu, _, _, copies, feeds in steps:
                    _inputs(fmu, copies, feeds, k, t)
                for fmu, ip, _, _, _ in steps:
                    _set_and_step(fmu, ip, t, step)
                for fmu, _, op, _, _ in steps:
                    get_outputs(fmu, op, t + step)
            done = k + 1
            left -= 1
            if left == 0:
                left = recorder.stride
                recorder.record(k + 1)
            _check(plan, t + step)
            for obs in observers:
                obs.observe(k, t + step)
            if bar is not None and (k + 1) % chunk == 0:
                bar(k + 1, n_steps)
    except BaseException:
        at[0] = done
        raise
    for fmu in plan.inst.values():
        fmu.time = start + n_steps * step
    return n_steps
