"""The step plan of the typed loop: any FMI 2.0 / 3.0 variable types, conversions and scaling.

A system takes this path (instead of `plan.py`'s Real-only plan, which the C kernel runs) when
an FMU is FMI 3.0 or a connected, fed or recorded variable is not an FMI 2.0 Real, or a
connection converts or scales (`needs_typed`). Values move between the instances' typed ports
through memoryviews; a connection's converter (`fmi.types.connection_rule`) runs on each copy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pvi_cosim.core.system import VarRef
from pvi_cosim.core.timegrid import TimeGrid
from pvi_cosim.cosim.algorithms import Action
from pvi_cosim.cosim.observers.typed_recorder import TypedRecorder
from pvi_cosim.cosim.plan import port_names
from pvi_cosim.cosim.validate import Checked
from pvi_cosim.fmi.fmu import FmuInstance
from pvi_cosim.fmi.typed_port import TypedPort
from pvi_cosim.fmi.types import FmiType, connection_rule

#: (destination view, index, source view, index, converter or None)
TypedCopy = tuple[memoryview, int, memoryview, int, Any]
#: (signal samples as a memoryview, destination view, index)
TypedFeed = tuple[memoryview, memoryview, int]


@dataclass
class TypedPlan:
    #: one base step: the algorithm's actions (op, index into `order`), `pvi_cosim.cosim.algorithms`
    schedule: list[Action]
    order: list[str]
    grid: TimeGrid
    inst: dict[str, FmuInstance]
    in_port: dict[str, TypedPort]
    out_port: dict[str, TypedPort]
    copies: dict[str, list[TypedCopy]]
    feeds: dict[str, list[TypedFeed]]
    recorder: TypedRecorder
    #: float outputs checked for finiteness after every step: (name, view, index)
    finite: list[tuple[str, memoryview, int]]
    #: limited outputs: (name, view, index, low, high)
    ranges: list[tuple[str, memoryview, int, float, float]]
    #: per component: base steps per communication step (multi-rate)
    every: dict[str, int]


def needs_typed(checked: Checked) -> bool:
    """True unless every FMU is FMI 2.0 co-simulation and every variable the run touches is a Real copied as is."""
    if any(info.version != "2.0" for info in checked.infos.values()):
        return True
    if any(checked.infos[c.name].interface(c.interface) == "model-exchange" for c in checked.system.components):
        return True  # a model-exchange unit steps through its solver, not a C doStep
    if any(c.convert is not None or c.scale is not None for c in checked.connections):
        return True
    refs = [*[c.source for c in checked.connections], *[c.target for c in checked.connections],
            *[r for refs in checked.inputs.values() for r in refs], *checked.record, *checked.limits]
    return any(checked.infos[r.component].variable(r.variable).type != "Real" for r in refs)


def signal_array(values: Any, t: FmiType) -> np.ndarray:
    """A signal's samples in the representation of the input it drives (float, int or bool)."""
    arr = np.asarray(values)
    if t.kind == "float":
        return np.ascontiguousarray(arr, dtype=float)
    if t.kind == "bool":
        return np.ascontiguousarray(arr != 0, dtype=bool)
    return np.ascontiguousarray(arr, dtype=np.uint64 if arr.dtype == np.uint64 else np.int64)


def build_typed_plan(checked: Checked, inst: dict[str, FmuInstance]) -> TypedPlan:
    in_names, out_names = port_names(checked, inst)
    in_port = {c: inst[c].typed_port(in_names[c]) for c in inst}
    out_port = {c: inst[c].typed_port(out_names[c]) for c in inst}

    def slot(ports: dict[str, TypedPort], ref: VarRef) -> tuple[memoryview, int, FmiType]:
        return ports[ref.component].slot(ref.variable)

    copies: dict[str, list[TypedCopy]] = {c: [] for c in inst}
    for i, conn in enumerate(checked.connections):
        dv, di, dt = slot(in_port, conn.target)
        sv, si, st = slot(out_port, conn.source)
        conv = connection_rule(st, dt, conn.convert, conn.scale, f"connections.{i}")
        if conv is None and st.kind == "bool" and dt.kind == "bool" and sv.format != dv.format:
            conv = bool if dv.format == "?" else int
        copies[conn.target.component].append((dv, di, sv, si, conv))
    feeds: dict[str, list[TypedFeed]] = {c: [] for c in inst}
    for name, refs in checked.inputs.items():
        for ref in refs:
            dv, di, dt = slot(in_port, ref)
            feeds[ref.component].append((memoryview(signal_array(checked.signals[name], dt)), dv, di))
    grid = checked.grid
    sources = []
    for r in checked.record:  # an array: one column per element, y[1], y[2], ...
        v, i, t = slot(out_port, r)
        elements = checked.infos[r.component].variable(r.variable).element_names()
        sources += [(f"{r.component}.{e}", v, i + j, t) for j, e in enumerate(elements)]
    recorder = TypedRecorder(sources, list(checked.signals.items()), grid.n_steps, checked.stride, grid.start,
                             grid.step)
    finite = []
    for c in checked.order:
        for name in out_names[c]:
            v, i, t = out_port[c].slot(name)
            if t.kind == "float":
                elements = checked.infos[c].variable(name).element_names()
                finite += [(f"{c}.{e}", v, i + j) for j, e in enumerate(elements)]
    ranges = [(str(r), *slot(out_port, r)[:2], lo, hi) for r, (lo, hi) in checked.limits.items()]
    return TypedPlan(checked.algorithm.schedule(len(checked.order)), checked.order, grid, inst, in_port, out_port,
                     copies, feeds, recorder, finite, ranges, checked.every)
