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
from pvi_cosim.core.timegrid import TimeGrid, stride
from pvi_cosim.fmi.checks import check_system, load_infos
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.fmi.platforms import isolation_modes
from pvi_cosim.toolchain import server

ALGORITHMS = ("sampled", "jacobi")


@dataclass(frozen=True)
class RunSpec:
    """How to run a system: the grid [s], the coupling algorithm, what to record and watch."""

    stop: float
    start: float = 0.0
    step: float = 1e-3
    algorithm: str = "sampled"
    #: seconds between recorded rows; a whole multiple of `step` (None: every step)
    output_interval: float | None = None
    #: "component.variable" -> (low, high): leaving the range ends the run as "unstable"
    limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: seconds a macro step may take before the watchdog ends the process (None: no watchdog)
    step_timeout: float | None = None
    #: relative tolerance given to every FMU (None: each FMU's DefaultExperiment tolerance, else none)
    tolerance: float | None = None
    #: FMU logging: False (default), True, or categories; a mapping gives it per component
    fmu_logging: Any = False
    #: set the signals' values at `start` before exitInitializationMode (the standard's order); False
    #: reproduces masters that set them only before the first step (fmpy's container FMU, libcosim)
    start_inputs: bool = True


@dataclass
class Checked:
    """A validated run: everything later stages need, computed once."""

    spec: RunSpec
    grid: TimeGrid
    stride: int
    infos: dict[str, FmuInfo]
    order: list[str]
    signals: dict[str, Any]
    record: list[VarRef]
    limits: dict[VarRef, tuple[float, float]]
    system: System
    #: where each component runs: "in-process", "process" or "wine" (`fmi.platforms.isolation_modes`)
    isolation: dict[str, str] = field(default_factory=dict)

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


def validate(system: System, spec: RunSpec, signals: dict[str, Any] | None = None,
             record: Sequence[VarRef | str] = ()) -> Checked:
    """Check `system` and `spec` against the FMUs' model descriptions; BadInput on the first problem."""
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
        if v.array or not v.fmi.recordable:
            raise BadInput(f"record.variables: {ref} is {'an array' if v.array else v.type}; float, integer "
                           "and Boolean scalars can be recorded")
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
    modes = isolation_modes(system, infos, server.wine() is not None)
    return Checked(spec, grid, rows_stride, infos, order, signals, record_refs, limit_refs, system, modes)
