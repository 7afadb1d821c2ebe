"""The master's Python executor: takes a `StepPlan`'s macro steps one by one (the C kernel's twin,
used when the kernel cannot be had or an observer must see every step)."""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable

import numpy as np

from pvi_cosim.cosim.observers import Observer
from pvi_cosim.cosim.plan import StepPlan
from pvi_cosim.fmi.fmu import _WARNING, FmuInstance, doubles


def run_loop(plan: StepPlan, observers: list[Observer], bar: Callable[[int, int], None] | None,
             at: list[int]) -> int:
    """Take the n_steps macro steps; returns n_steps. On an exception `at[0]` is the number of steps
    completed (a step whose FMU calls all returned counts, even if an observer raised after it).

    Everything a step needs is bound to locals first: the C functions with their ready argument
    tuples (`RealPort.call_args`), the copy plan, the signals as memoryviews (item reads give Python
    floats without numpy's per-item boxing), and one `c_double` for t whose value is updated. The
    guards' own `observe` runs only when the cheap check here fails, to raise the same message.
    """
    algorithm, order, inst = plan.algorithm, plan.order, plan.inst
    in_port, out_port, copies, feeds, recorder = plan.in_port, plan.out_port, plan.copies, plan.feeds, plan.recorder
    start, step, n_steps = plan.grid.start, plan.grid.step, plan.grid.n_steps
    # Element access through memoryviews of the ctypes buffers: about 4x cheaper than ctypes' own
    # item access (a sum over both output ports: 0.2 instead of 1.1 us).
    h = ctypes.c_double(step)
    tt = ctypes.c_double(start)
    true = ctypes.c_int(1)
    steps = []
    for c in order:
        fmu = inst[c]
        ip, op = in_port[c], out_port[c]
        feed = [(memoryview(np.ascontiguousarray(f.values, dtype=float)), doubles(f.port.values), f.index)
                for f in feeds[c]]
        cps = [(doubles(dst), di, doubles(src), si) for dst, di, src, si in copies[c]]
        fast = fmu.fast
        steps.append((cps, feed, fast.set_real, ip.call_args if ip.size else None, fast.do_step,
                      fast.c_obj, fast.get_real, op.call_args if op.size else None, fmu))
    finite = [doubles(p.values)[: p.size] for p in (out_port[c] for c in order) if p.size]
    finite_guard, range_guard = plan.finite, plan.ranges
    watched = [(doubles(port.values), idx, lo, hi) for _, port, idx, lo, hi in range_guard.watched] \
        if range_guard else []
    stride = recorder.stride
    record = recorder.record
    chunk = max(1, n_steps // 200)
    isfinite = math.isfinite
    sampled = algorithm == "sampled"
    left = stride
    done = 0
    def set_and_step(set_real, set_args, do_step, cobj, fmu: FmuInstance, t: float) -> None:  # noqa: ANN001
        if set_args is not None:
            status = set_real(*set_args)
            if status > _WARNING:
                fmu.time = t
                raise fmu.fail("fmi2SetReal", status)
        fmu.in_step = True  # the step watchdog names the FMU that does not return
        status = do_step(cobj, tt, h, true)
        fmu.in_step = False
        if status > _WARNING:
            fmu.time = t
            raise fmu.fail(f"fmi2DoStep({t:.6g}, {step:.6g})", status)

    try:  # the steps completed when something raised are kept in at[0]
        for k in range(n_steps):
            t = start + k * step
            tt.value = t
            if sampled:
                # Gauss-Seidel: each FMU reads what the FMUs before it in `order` have just produced.
                for cps, feed, set_real, set_args, do_step, cobj, get_real, get_args, fmu in steps:
                    for dst, di, src, si in cps:
                        dst[di] = src[si]
                    for values, dst, di in feed:
                        dst[di] = values[k]
                    set_and_step(set_real, set_args, do_step, cobj, fmu, t)
                    if get_args is not None:
                        status = get_real(*get_args)
                        if status > _WARNING:
                            fmu.time = t + step
                            raise fmu.fail("fmi2GetReal", status)
            else:
                # Jacobi: all inputs come from the outputs at t_k, before any FMU has stepped.
                for cps, feed, *_ in steps:
                    for dst, di, src, si in cps:
                        dst[di] = src[si]
                    for values, dst, di in feed:
                        dst[di] = values[k]
                for _c, _f, set_real, set_args, do_step, cobj, _g, _a, fmu in steps:
                    set_and_step(set_real, set_args, do_step, cobj, fmu, t)
                for *_, get_real, get_args, fmu in steps:
                    if get_args is not None:
                        status = get_real(*get_args)
                        if status > _WARNING:
                            fmu.time = t + step
                            raise fmu.fail("fmi2GetReal", status)
            done = k + 1
            # Observers, in the order recorder, finite guard, range guard, the caller's.
            left -= 1
            if left == 0:
                left = stride
                record(k + 1)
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
            if bar is not None and (k + 1) % chunk == 0:
                bar(k + 1, n_steps)
    except BaseException:
        at[0] = done
        raise
    for fmu in inst.values():
        fmu.time = start + n_steps * step
    return n_steps
