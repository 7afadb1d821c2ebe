"""The master's Python executor for Real-only FMI 2.0 systems: takes a `StepPlan`'s base steps one
by one (the C kernel's twin, used when the kernel cannot be had)."""

from __future__ import annotations

import ctypes
import math

import numpy as np

from pvi_cosim.cosim.algorithms import INPUTS, STEP, stages
from pvi_cosim.cosim.observers import Observer
from pvi_cosim.cosim.plan import StepPlan
from pvi_cosim.fmi.fmu import _WARNING, FmuInstance, doubles


class _UnitStep:
    """What one unit's actions need, bound once: its copies and feeds as memoryviews, its C
    functions with their ready argument tuples (`RealPort.call_args`), its rate."""

    __slots__ = ("copies", "feeds", "set_real", "set_args", "do_step", "cobj", "get_real", "get_args", "fmu",
                 "every", "h")

    def __init__(self, plan: StepPlan, c: str) -> None:
        fmu = plan.inst[c]
        ip, op = plan.in_port[c], plan.out_port[c]
        self.feeds = [(memoryview(np.ascontiguousarray(f.values, dtype=float)), doubles(f.port.values), f.index)
                      for f in plan.feeds[c]]
        self.copies = [(doubles(dst), di, doubles(src), si) for dst, di, src, si in plan.copies[c]]
        fast = fmu.fast
        self.set_real, self.set_args = fast.set_real, (ip.call_args if ip.size else None)
        self.do_step, self.cobj = fast.do_step, fast.c_obj
        self.get_real, self.get_args = fast.get_real, (op.call_args if op.size else None)
        self.fmu: FmuInstance = fmu
        self.every = plan.every[c]
        self.h = ctypes.c_double(plan.grid.step * self.every)


class RealLoop:
    """Takes the plan's base steps in Python; `advance(k_end)` steps from `k` to `k_end`. On an
    exception `k` is the number of steps completed (a step whose FMU calls all returned counts, even
    if an observer raised after it).

    Everything a step needs is bound first: the C functions with their ready argument tuples, the
    copy plan, the signals as memoryviews (item reads give Python floats without numpy's per-item
    boxing), one `c_double` for t whose value is updated. The guards' own `observe` runs only when
    the cheap check here fails, to raise the same message. `observers` are called after every step
    (the interrupt check and the watchdog's heartbeat).
    """

    def __init__(self, plan: StepPlan, observers: list[Observer]) -> None:
        self.plan = plan
        self.k = 0
        self.observers = observers
        units = [_UnitStep(plan, c) for c in plan.order]
        self.stages = [(op, [units[i] for i in idx]) for op, idx in stages(plan.schedule)]
        self.multirate = any(u.every != 1 for u in units)
        # Element access through memoryviews of the ctypes buffers: about 4x cheaper than ctypes' own
        # item access (a sum over both output ports: 0.2 instead of 1.1 us).
        self.finite = [doubles(p.values)[: p.size] for p in (plan.out_port[c] for c in plan.order) if p.size]
        self.watched = [(doubles(port.values), idx, lo, hi) for _, port, idx, lo, hi in plan.ranges.watched] \
            if plan.ranges else []
        self.left = plan.recorder.stride
        self.tt = ctypes.c_double(plan.grid.start)

    def advance(self, k_end: int) -> None:
        plan = self.plan
        start, step = plan.grid.start, plan.grid.step
        stride, record = plan.recorder.stride, plan.recorder.record
        finite_guard, range_guard, finite, watched = plan.finite, plan.ranges, self.finite, self.watched
        observers, all_stages, multirate = self.observers, self.stages, self.multirate
        isfinite = math.isfinite
        tt = self.tt
        true = _TRUE
        left = self.left
        for k in range(self.k, k_end):
            t = start + k * step
            tt.value = t
            for op, units in all_stages:
                for u in units:
                    if multirate and k % u.every:
                        continue  # between its own instants a slower unit is left alone
                    if op == INPUTS:
                        for dst, di, src, si in u.copies:
                            dst[di] = src[si]
                        for values, dst, di in u.feeds:
                            dst[di] = values[k]
                    elif op == STEP:
                        fmu = u.fmu
                        if u.set_args is not None:
                            status = u.set_real(*u.set_args)
                            if status > _WARNING:
                                fmu.time = t
                                raise fmu.fail("fmi2SetReal", status)
                        fmu.in_step = True  # the step watchdog names the FMU that does not return
                        status = u.do_step(u.cobj, tt, u.h, true)
                        fmu.in_step = False
                        if status > _WARNING:
                            raise fmu.step_error(t, u.h.value, status)
                    elif u.get_args is not None:
                        status = u.get_real(*u.get_args)
                        if status > _WARNING:
                            u.fmu.time = t + u.h.value
                            raise u.fmu.fail("fmi2GetReal", status)
            self.k = k + 1
            # Observers, in the order recorder, finite guard, range guard, interrupt check, watchdog.
            left -= 1
            if left == 0:
                left = stride
                record(k + 1)
            self.left = left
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

    def close(self) -> None:
        """Nothing to release (the kernel's executor unshares its counters here)."""


_TRUE = ctypes.c_int(1)
