"""The step plan: from a validated system and its instances, the buffers and copies one macro step
works through — ports, connection copies, signal feeds, the recorder and the guards.

Both executors (the Python loop in `loop.py`, the C kernel in `kernel/`) take a `StepPlan` and make
the same FMI calls in the same order: the algorithm's schedule (`algorithms.py`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from pvi_cosim.core.system import VarRef
from pvi_cosim.core.timegrid import TimeGrid
from pvi_cosim.cosim.algorithms import Action
from pvi_cosim.cosim.manipulators import SignalFeed, is_stream
from pvi_cosim.cosim.observers import Observer
from pvi_cosim.cosim.observers.guards import FiniteGuard, RangeGuard
from pvi_cosim.cosim.observers.recorder import Recorder
from pvi_cosim.cosim.validate import Checked
from pvi_cosim.fmi.fmu import FmuInstance, RealPort

#: (destination port values, index, source port values, index): one connection's copy
Copy = tuple[object, int, object, int]


@dataclass
class StepPlan:
    #: one base step: the algorithm's actions (op, index into `order`), `pvi_cosim.cosim.algorithms`
    schedule: list[Action]
    order: list[str]
    grid: TimeGrid
    inst: dict[str, FmuInstance]
    in_port: dict[str, RealPort]  # per component: the inputs written every step
    out_port: dict[str, RealPort]  # per component: the outputs read every step
    copies: dict[str, list[Copy]]  # per destination component
    feeds: dict[str, list[SignalFeed]]  # per destination component
    recorder: Recorder
    finite: FiniteGuard
    ranges: RangeGuard | None
    #: per component: base steps per communication step (multi-rate)
    every: dict[str, int]

    @property
    def guards(self) -> list[Observer]:
        return [self.finite] if self.ranges is None else [self.finite, self.ranges]


def _add(names: dict[str, None], name: str) -> None:
    names.setdefault(name)  # a dict as an ordered set: a list's `in` made 20 000 outputs quadratic


def port_names(checked: Checked, components: Iterable[str]) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """Per component, the inputs written every step (connection targets, fed inputs) and the outputs
    read every step (connection sources, recorded and limited variables), each once, in first-use order."""
    in_names: dict[str, dict[str, None]] = {c: {} for c in components}
    out_names: dict[str, dict[str, None]] = {c: {} for c in in_names}
    for conn in checked.connections:
        _add(in_names[conn.target.component], conn.target.variable)
        _add(out_names[conn.source.component], conn.source.variable)
    for refs in checked.inputs.values():
        for ref in refs:
            _add(in_names[ref.component], ref.variable)
    for ref in [*checked.record, *checked.limits]:
        _add(out_names[ref.component], ref.variable)
    return {c: list(v) for c, v in in_names.items()}, {c: list(v) for c, v in out_names.items()}


def build_plan(checked: Checked, inst: dict[str, FmuInstance], *, streams: bool) -> StepPlan:
    """The plan for `inst` (instantiated from `checked`). With `streams` a stream signal stays a
    stream (the C kernel evaluates it chunk by chunk); else every signal becomes an array."""
    system_inputs = checked.inputs
    in_names, out_names = port_names(checked, inst)
    in_port = {c: inst[c].port(in_names[c]) for c in inst}
    out_port = {c: inst[c].port(out_names[c]) for c in inst}

    def slot(ports: dict[str, RealPort], ref: VarRef) -> tuple[RealPort, int]:
        p = ports[ref.component]
        return p, p.index[ref.variable]

    copies: dict[str, list[Copy]] = {c: [] for c in inst}
    for conn in checked.connections:
        dp, di = slot(in_port, conn.target)
        sp, si = slot(out_port, conn.source)
        copies[conn.target.component].append((dp.values, di, sp.values, si))
    feeds: dict[str, list[SignalFeed]] = {c: [] for c in inst}
    signals = checked.signals
    for name, refs in system_inputs.items():
        values = signals[name] if streams and is_stream(signals[name]) \
            else np.ascontiguousarray(signals[name], dtype=float)
        for ref in refs:
            p, i = slot(in_port, ref)
            feeds[ref.component].append(SignalFeed(name, values, p, i))
    grid = checked.grid
    recorder = Recorder([(str(r), *slot(out_port, r)) for r in checked.record],
                        [(n, v if is_stream(v) else np.asarray(v, dtype=float)) for n, v in signals.items()],
                        grid.n_steps, checked.stride, grid.start, grid.step)
    finite = FiniteGuard([(c, out_port[c]) for c in checked.order])
    ranges = RangeGuard([(str(r), *slot(out_port, r), lo, hi) for r, (lo, hi) in checked.limits.items()]) \
        if checked.limits else None
    return StepPlan(checked.algorithm.schedule(len(checked.order)), checked.order, grid, inst, in_port, out_port,
                    copies, feeds, recorder, finite, ranges, checked.every)
