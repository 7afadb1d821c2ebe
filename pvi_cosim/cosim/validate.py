"""Validate a run before anything is instantiated: the one check every engine shares.

`validate(system, spec, signals, record)` refuses a bad grid, algorithm, signal, record or limit
with BadInput (one line naming the key) and returns what the run needs: the time grid, the record
stride, the FMUs' model descriptions and the parsed variable references.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import run_memory_problem
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.core.timegrid import TimeGrid, rate, stride
from pvi_cosim.cosim.algorithms import ALGORITHMS as _ALGORITHMS
from pvi_cosim.cosim.algorithms import Algorithm
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.fmi.checks import check_system, load_infos
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.fmi.platforms import isolation_modes
from pvi_cosim.toolchain import server

ALGORITHMS = tuple(_ALGORITHMS)


#: the options of a run (the name the engines used before `RunOptions`)
RunSpec = RunOptions


@dataclass
class Checked:
    """A validated run: everything later stages need, computed once."""

    spec: RunOptions
    grid: TimeGrid
    stride: int
    infos: dict[str, FmuInfo]
    order: list[str]
    signals: dict[str, Any]
    record: list[VarRef]
    limits: dict[VarRef, tuple[float, float]]
    system: System
    #: per component: base steps per communication step (1 unless `Component.step` says otherwise)
    every: dict[str, int]
    #: where each component runs: "in-process", "process" or "wine" (`fmi.platforms.isolation_modes`)
    isolation: dict[str, str] = field(default_factory=dict)

    @property
    def algorithm(self) -> Algorithm:
        return _ALGORITHMS[self.spec.algorithm]

    @property
    def multirate(self) -> bool:
        return any(n != 1 for n in self.every.values())

    @property
    def connections(self) -> list:
        return self.system.connections

    @property
    def inputs(self) -> dict[str, list[VarRef]]:
        return self.system.inputs

    def logging(self, component: str) -> bool | list[str]:
        """What `component` logs: False, True or a list of categories."""
        setting = self.spec.fmu_logging
        if isinstance(setting, dict):
            setting = setting.get(component, False)
        return setting if isinstance(setting, bool) else list(setting)

    def tolerance(self, component: str) -> float | None:
        """The tolerance given to `component`: the run's, else its DefaultExperiment's, else none."""
        return self.spec.tolerance if self.spec.tolerance is not None else self.infos[component].default_tolerance

    def start_inputs(self, component: str) -> dict[str, Any]:
        """The signals' values at the start time for `component`'s inputs (set before
        exitInitializationMode, as the standard and fmpy do)."""
        out: dict[str, Any] = {}
        if not self.spec.start_inputs:
            return out
        for name, refs in self.inputs.items():
            for ref in refs:
                if ref.component == component:
                    value = first_sample(self.signals[name])
                    kind = self.infos[component].variable(ref.variable).fmi.kind
                    out[ref.variable] = bool(value != 0) if kind == "bool" else value
        return out


def first_sample(values: Any) -> Any:
    """Sample 0 of a signal (an array, or a stream evaluated at that one index)."""
    if isinstance(values, np.ndarray):
        return values[0]
    return np.asarray(values.take(np.arange(1)))[0]


def _check_refs(refs: Sequence[VarRef], infos: dict[str, FmuInfo], key: str) -> None:
    for ref in refs:
        if ref.component not in infos:
            raise BadInput(f"{key}: no component named {ref.component!r}")
        infos[ref.component].variable(ref.variable)


def validate(system: System, spec: RunOptions, signals: dict[str, Any] | None = None,
             record: Sequence[VarRef | str] | None = None) -> Checked:
    """Check `system` and `spec` against the FMUs' model descriptions; BadInput on the first problem.
    `signals` and `record` default to the options' own."""
    signals = spec.signals if signals is None else signals
    record = spec.record if record is None else record
    if spec.step_timeout is not None and not (math.isfinite(spec.step_timeout) and spec.step_timeout > 0):
        raise BadInput(f"experiment.step_timeout: must be a positive number of seconds, got {spec.step_timeout!r}")
    if spec.algorithm not in ALGORITHMS:
        raise BadInput(f"experiment.algorithm: {spec.algorithm!r} is not one of {', '.join(ALGORITHMS)}")
    grid = TimeGrid.of(spec.start, spec.stop, spec.step)
    rows_stride = stride(spec.output_interval, spec.step)
    problem = run_memory_problem(grid.n_steps, rows_stride, len(record) + len(signals or {}), False)
    if problem:
        raise BadInput(f"record: {problem}")
    signals = dict(signals or {})
    for name in system.inputs:
        if name not in signals:
            raise BadInput(f"inputs.{name}: no signal of that name is defined by the disturbances")
        if len(signals[name]) != grid.n_steps + 1:
            raise BadInput(f"signal {name}: {len(signals[name])} samples for {grid.n_steps + 1} grid points")
    if spec.tolerance is not None and not (math.isfinite(spec.tolerance) and spec.tolerance > 0):
        raise BadInput(f"experiment.tolerance: must be a positive number, got {spec.tolerance!r}")
    record_refs = [r if isinstance(r, VarRef) else VarRef.parse(r) for r in record]
    infos = load_infos(system)
    check_system(system, infos)
    _check_refs(record_refs, infos, "record.variables")
    for ref in record_refs:
        v = infos[ref.component].variable(ref.variable)
        if not v.fmi.recordable:
            raise BadInput(f"record.variables: {ref} is {v.type}; float, integer and Boolean variables can be "
                           "recorded")
        if v.sized_by:
            raise BadInput(f"record.variables: {ref} is an array whose size the structural parameter "
                           f"{', '.join(v.sized_by)} sets; pvi-cosim records arrays of fixed size only")
        if v.array and v.size == 0:
            raise BadInput(f"record.variables: {ref} is an empty array (shape {v.shape}); nothing to record")
    limit_refs = {VarRef.parse(k): v for k, v in spec.limits.items()}
    _check_refs(list(limit_refs), infos, "limits")
    for ref in limit_refs:
        if infos[ref.component].variable(ref.variable).fmi.kind != "float":
            raise BadInput(f"limits: {ref} is not a float variable; limits watch Real / Float outputs")
    if isinstance(spec.fmu_logging, dict):
        for comp in spec.fmu_logging:
            if comp not in infos:
                raise BadInput(f"fmu_logging.{comp}: no component named {comp!r} (components: {', '.join(infos)})")
    order = system.order or [c.name for c in system.components]
    every = {c.name: rate(c.step, grid, f"components.{c.name}.step") for c in system.components}
    modes = isolation_modes(system, infos, server.wine() is not None)
    return Checked(spec, grid, rows_stride, infos, order, signals, record_refs, limit_refs, system, every, modes)
