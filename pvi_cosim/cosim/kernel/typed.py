"""The typed kernel: a `TypedPlan` (FMI 2.0 / 3.0, any numeric type, multi-rate) stepped in C
(`pvi_run_typed_chunk` in step_kernel.c), with the typed loop's results to the bit.

`layout(plan)` lays the plan out for the kernel, or says why it cannot (then the master runs the
typed loop in Python): a unit that is not an in-process FMU with C entry points, a `convert:
round` connection (its rounding rule stays in Python), a signal that does not fit the input it
drives. A copy that would not fit its input at run time (a Float64 above the Float32 range, an
integer out of the narrower type's range) stops the chunk and the typed loop's own code raises the
error, so messages are the same.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from pvi_cosim.cosim.typed_loop import _check, _inputs
from pvi_cosim.cosim.typed_plan import TypedPlan

i64, i32, dbl, vp = ctypes.c_int64, ctypes.c_int32, ctypes.c_double, ctypes.c_void_p

#: the kernel's type codes by memoryview format (FMI 2.0 Boolean is a C int: "i")
CODES = {"d": 0, "f": 1, "b": 2, "B": 3, "h": 4, "H": 5, "i": 6, "I": 7, "q": 8, "Q": 9, "?": 10}
_DTYPES = {"d": np.float64, "f": np.float32, "b": np.int8, "B": np.uint8, "h": np.int16, "H": np.uint16,
           "i": np.int32, "I": np.uint32, "q": np.int64, "Q": np.uint64, "?": np.bool_}
_CAST, _SCALE, _REAL = 0, 1, 2
#: the record's column types (float64, int64, uint64, int8 for Booleans) by numpy type string
_COLUMNS = {"f8": 0, "i8": 8, "u8": 9, "i1": 2}


class TCall(ctypes.Structure):
    _fields_ = [("fn", vp), ("vr", vp), ("nvr", i64), ("values", vp), ("nvalues", i64)]


class TFmu(ctypes.Structure):
    _fields_ = [("component", vp), ("do_step", vp), ("fmi3", i64), ("set_begin", i64), ("set_end", i64),
                ("get_begin", i64), ("get_end", i64), ("copy_begin", i64), ("copy_end", i64),
                ("feed_begin", i64), ("feed_end", i64), ("every", i64), ("h", dbl)]


class TCopy(ctypes.Structure):
    _fields_ = [("dst", vp), ("src", vp), ("dst_type", i32), ("src_type", i32), ("conv", i32), ("pad", i32),
                ("scale", dbl)]


class TFeed(ctypes.Structure):
    _fields_ = [("dst", vp), ("base", vp), ("size", i64)]


class TValue(ctypes.Structure):
    _fields_ = [("value", vp), ("type", i64)]


class TRange(ctypes.Structure):
    _fields_ = [("value", vp), ("type", i64), ("lo", dbl), ("hi", dbl)]


class TColumn(ctypes.Structure):
    _fields_ = [("src", vp), ("src_type", i64), ("column", vp), ("column_type", i64)]


class TOp(ctypes.Structure):
    _fields_ = [("op", i32), ("fmu", i32)]


class TPlan(ctypes.Structure):
    _fields_ = [("n_fmu", i64), ("fmus", vp), ("calls", vp), ("copies", vp), ("feeds", vp),
                ("n_finite", i64), ("finite", vp), ("n_range", i64), ("ranges", vp),
                ("n_columns", i64), ("columns", vp), ("stride", i64), ("start", dbl), ("step", dbl),
                ("n_ops", i64), ("ops", vp), ("interrupt", vp), ("beat", vp), ("in_step", vp), ("rows", vp),
                ("k", i64), ("left", i64), ("fail_fmu", i64), ("fail_call", i64), ("fail_status", i64)]


def _addr(view: memoryview, i: int) -> int:
    """The address of item `i` of a memoryview on a port's ctypes buffer."""
    if not isinstance(view.obj, ctypes.Array):
        raise Unsupported("a value buffer that is not a ctypes array")
    return ctypes.addressof(view.obj) + i * view.itemsize


def _array(struct: type, items: list[Any]) -> ctypes.Array:
    return (struct * max(1, len(items)))(*items)


def _fn(fn: Any) -> int:
    return ctypes.cast(fn, ctypes.c_void_p).value or 0


class Unsupported(Exception):
    """The plan has something only the Python typed loop does (the reason is the message)."""


def _conversion(conn: Any) -> tuple[int, float]:
    if conn.convert == "round":
        raise Unsupported(f"{conn.source} -> {conn.target}: convert: round")
    if conn.convert == "real":
        return _REAL, 0.0
    return (_SCALE, float(conn.scale)) if conn.scale is not None else (_CAST, 0.0)


class TypedKernelPlan:
    """A `TypedPlan` as the kernel's `tplan` struct and every array it points into (kept alive here)."""

    def __init__(self, plan: TypedPlan, checked: Any, interrupt: Any, beat: int) -> None:
        fmus, calls, copies, feeds = [], [], [], []
        self.keep: list[Any] = []
        #: the FMI function of each call, for a failure's message
        self.calls: list[str] = []
        conns: dict[str, list[Any]] = {c: [] for c in plan.order}
        for conn in checked.connections:
            conns[conn.target.component].append(conn)
        for c in plan.order:
            unit = plan.inst[c]
            entry = getattr(unit, "c_step", None)
            if entry is None or not entry[0]:
                raise Unsupported(f"{c}: no C entry points")
            fmi3 = unit.version != "2.0"
            set_begin = len(calls)
            calls += [self._call(g, True) for g in plan.in_port[c].groups]
            get_begin = len(calls)
            calls += [self._call(g, False) for g in plan.out_port[c].groups]
            copy_begin = len(copies)
            for conn, (dv, di, sv, si, _conv) in zip(conns[c], plan.copies[c], strict=True):
                conv, scale = _conversion(conn)
                copies.append(TCopy(_addr(dv, di), _addr(sv, si), CODES[dv.format], CODES[sv.format], conv, 0, scale))
            feed_begin = len(feeds)
            for values, dv, di in plan.feeds[c]:
                arr = np.asarray(values)
                with np.errstate(over="ignore", invalid="ignore"):
                    typed = arr.astype(_DTYPES[dv.format])
                if not np.array_equal(typed, arr, equal_nan=arr.dtype.kind == "f"):
                    raise Unsupported(f"{c}: a signal's values do not fit its input")
                self.keep.append(typed)
                feeds.append(TFeed(_addr(dv, di), typed.ctypes.data, typed.itemsize))
            fmus.append(TFmu(component=entry[1], do_step=entry[0], fmi3=int(fmi3), set_begin=set_begin,
                             set_end=get_begin, get_begin=get_begin, get_end=len(calls), copy_begin=copy_begin,
                             copy_end=len(copies), feed_begin=feed_begin, feed_end=len(feeds),
                             every=plan.every[c], h=plan.grid.step * plan.every[c]))
        finite = [TValue(_addr(v, i), CODES[v.format]) for _, v, i in plan.finite]
        ranges = [TRange(_addr(v, i), CODES[v.format], lo, hi) for _, v, i, lo, hi in plan.ranges]
        rec = plan.recorder
        columns = [TColumn(_addr(mv, idx), CODES[mv.format], col.ctypes.data, _COLUMNS[col.dtype.str[1:]])
                   for col, mv, idx in rec.copies]
        ops = [TOp(op, i) for op, i in plan.schedule]
        self.beat, self.in_step, self.rows = ctypes.c_int64(beat), ctypes.c_int32(-1), ctypes.c_int64(rec.rows)
        self.arrays = {name: _array(struct, items) for name, struct, items in (
            ("fmus", TFmu, fmus), ("calls", TCall, calls), ("copies", TCopy, copies), ("feeds", TFeed, feeds),
            ("finite", TValue, finite), ("ranges", TRange, ranges), ("columns", TColumn, columns), ("ops", TOp, ops))}
        a = {name: ctypes.addressof(arr) for name, arr in self.arrays.items()}
        self.struct = TPlan(
            n_fmu=len(fmus), fmus=a["fmus"], calls=a["calls"], copies=a["copies"], feeds=a["feeds"],
            n_finite=len(finite), finite=a["finite"], n_range=len(ranges), ranges=a["ranges"],
            n_columns=len(columns), columns=a["columns"], stride=rec.stride, start=plan.grid.start,
            step=plan.grid.step, n_ops=len(ops), ops=a["ops"], interrupt=ctypes.addressof(interrupt),
            beat=ctypes.addressof(self.beat), in_step=ctypes.addressof(self.in_step),
            rows=ctypes.addressof(self.rows), k=0, left=rec.stride, fail_fmu=-1, fail_call=-1, fail_status=0)

    def _call(self, group: Any, setter: bool) -> TCall:
        """One set or get call of a port's group; `self.calls` names it for a failure message."""
        _c, vrs, nvr, values, *rest = group.args
        self.calls.append(group.setter if setter else group.getter)
        return TCall(_fn(group.set_fn if setter else group.get_fn), ctypes.addressof(vrs), nvr.value,
                     ctypes.addressof(values), (rest[0] if rest else nvr).value)


class TypedKernelLoop:
    """Takes a typed plan's base steps in the kernel; the contract of `pvi_cosim.cosim.loop.RealLoop`
    (`advance(k_end)`, `k`, `close()`), the typed loop's results and messages."""

    def __init__(self, kernel: Any, layout: TypedKernelPlan, plan: TypedPlan, sigint: Any, watchdog: Any,
                 phase: Any, keep_gil: bool) -> None:
        self.plan, self.kp, self.sigint, self.watchdog = plan, layout, sigint, watchdog
        self.chunk = kernel.typed_gil if keep_gil else kernel.typed_nogil
        self.pointer = ctypes.byref(layout.struct)
        plan.recorder.share_rows(layout.rows)
        if watchdog is not None:
            watchdog.follow(layout.beat)
        in_step, order = layout.in_step, plan.order
        phase.in_step = lambda: order[in_step.value] if in_step.value >= 0 else None

    @property
    def k(self) -> int:
        return self.kp.struct.k

    def advance(self, k_end: int) -> None:
        from pvi_cosim.cosim import kernel as _k

        s, plan = self.kp.struct, self.plan
        grid = plan.grid
        while s.k < k_end:
            rc = self.chunk(self.pointer, min(k_end, s.k + _k.CHUNK))
            if rc == _k._FAILED:
                self._raise_failure()
            if rc == _k._BAD_INPUT:  # the Python loop's copy raises the error, with its message
                c = plan.order[s.fail_fmu]
                _inputs(plan.inst[c], plan.copies[c], [], s.k, grid.t(s.k))
                raise RuntimeError(f"typed kernel: the copies into {c} did fit at step {s.k}")
            if rc in (_k._NON_FINITE, _k._OUT_OF_RANGE):
                _check(plan, grid.t(s.k))
                raise RuntimeError(f"typed kernel: the guards did not confirm step {s.k - 1}")
            if rc == _k._TERMINATED:
                c = plan.order[s.fail_fmu]
                h = grid.step * plan.every[c]
                raise plan.inst[c].ended(grid.t(s.k) - h, h)  # type: ignore[attr-defined]
            if rc == _k._INTERRUPTED or self.sigint.set:
                raise KeyboardInterrupt
            if rc != 0:
                raise RuntimeError(f"typed kernel returned {rc}")

    def _raise_failure(self) -> None:
        s, plan = self.kp.struct, self.plan
        c = plan.order[s.fail_fmu]
        unit = plan.inst[c]
        t = plan.grid.t(s.k)
        h = plan.grid.step * plan.every[c]
        if s.fail_call < 0:
            raise unit.step_error(t, h, s.fail_status)  # type: ignore[attr-defined]
        call = self.kp.calls[s.fail_call]
        unit.time = t if "Set" in call else t + h
        raise unit.fail(call, s.fail_status)

    def close(self) -> None:
        self.plan.recorder.share_rows(None)
        if self.watchdog is not None:
            self.watchdog.follow(None)
            self.watchdog.beat = self.kp.beat.value
