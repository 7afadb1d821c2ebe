"""Prepare a scenario's cases for a run: resolve and check each case's system against its FMUs, and
make the disturbance signals on the scenario's grid."""

from __future__ import annotations

from typing import Any

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import run_memory_problem
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.core.timegrid import TimeGrid, stride
from pvi_cosim.fmi.checks import check_system, fmu_info, load_infos
from pvi_cosim.fmi.fmu import FmuInfo, Variable
from pvi_cosim.fmi.platforms import isolation_modes
from pvi_cosim.scenario import metric_inputs
from pvi_cosim.scenario.schema import SIGNALS, Scenario
from pvi_cosim.signals import disturbances
from pvi_cosim.signals.table_kind import table_signals
from pvi_cosim.toolchain import server


def prepare(scenario: Scenario, cases: list[str] | None = None) -> dict[str, System]:
    """Validate and resolve every case's system against its FMUs' model descriptions."""
    names = cases or scenario.cases
    systems: dict[str, System] = {}
    for case in names:
        system = scenario.system(case)
        infos = load_infos(system)
        check_system(system, infos, where=scenario.where, param_keys=scenario.parameter_keys(case))
        scenario.check_roles(case, infos)
        isolation_modes(system, infos, server.wine() is not None, where=scenario.where)
        metric_inputs.check(scenario.where, scenario.model.analysis, scenario.metric_inputs(case), infos)
        _check_watched(scenario, case, infos)
        _check_memory(scenario, case)
        systems[case] = system
    return systems


def _check_watched(scenario: Scenario, case: str, infos: dict[str, FmuInfo]) -> None:
    """The recorded and the `limits` variables of `case`, each refused under the key that names it
    (the master checks them again, but only when the case starts and without the file)."""
    where = scenario.where

    def variable(ref: str, key: str) -> Variable:
        r = VarRef.parse(ref)
        if r.component not in infos:
            raise BadInput(f"{where}: {key}: no component named {r.component!r} (components: {', '.join(infos)})")
        try:
            return infos[r.component].variable(r.variable)
        except BadInput as exc:
            raise BadInput(f"{where}: {key}: {r.component}: {exc}") from None

    for ref, key in scenario.record_sources(case).items():
        v = variable(ref, key)
        if v.array or not v.fmi.recordable:
            raise BadInput(f"{where}: {key}: {ref} is {'an array' if v.array else v.type}; float, integer and "
                           "Boolean scalars can be recorded")
    for ref in scenario.model.limits:
        if variable(ref, f"limits.{ref}").fmi.kind != "float":
            raise BadInput(f"{where}: limits.{ref}: {ref} is not a float variable; limits watch Real / Float outputs")


def _check_memory(scenario: Scenario, case: str) -> None:
    """Refuse, before any signal or record is allocated, a case whose record would not fit."""
    m = scenario.model
    exp = m.experiment
    n_steps = TimeGrid.of(exp.start, exp.stop, exp.step).n_steps
    columns = len(scenario.record_variables(case)) + len(SIGNALS)
    problem = run_memory_problem(n_steps, stride(m.record.interval, exp.step), columns,
                                 disturbances.has_base_motion(m.disturbances))
    if problem:
        raise BadInput(f"{scenario.where}: record: {problem}")


def signal_grid(scenario: Scenario) -> np.ndarray:
    exp = scenario.model.experiment
    return TimeGrid.of(exp.start, exp.stop, exp.step).points()


def case_signals(scenario: Scenario, sources: dict[str, object]) -> dict[str, Any]:
    """The disturbance signals of the scenario's grid, as arrays or streams (`disturbances.evaluate_streams`:
    the same values as `disturbances.evaluate(sources, signal_grid(scenario), ...)`, less memory)."""
    exp = scenario.model.experiment
    grid = TimeGrid.of(exp.start, exp.stop, exp.step)
    return disturbances.evaluate_streams(sources, grid.start, grid.step, grid.n_steps, scenario.where)


def param_value(system: System, ref: str, default: Any = None) -> Any:
    """Value of parameter `ref` ("component.variable") in `system`: the scenario's, else the FMU's start value."""
    r = VarRef.parse(ref)
    try:
        comp = system.component(r.component)
    except KeyError:
        return default
    if r.variable in comp.parameters:
        return comp.parameters[r.variable]
    info = fmu_info(comp.fmu)
    var = info.variables.get(r.variable)
    if var is None or var.start is None:
        return default
    return {"true": True, "false": False}.get(str(var.start), var.start)


def routed_signals(scenario: Scenario, system: System, sources: dict[str, object],
                   sigs: dict[str, Any]) -> dict[str, Any]:
    """The signals `system` routes to inputs, in its `inputs` order: the PVI signals from `sigs`
    (`case_signals`), each `<table>.<column>` sampled for the input it drives. Signals that drive
    nothing are left out (so they are not recorded either). A table value that does not fit its
    input is refused (file, row, column) here, before any FMU is instantiated."""
    infos = load_infos(system)
    routes = {name: [(f"{r}", infos[r.component].variable(r.variable)) for r in refs]
              for name, refs in system.inputs.items() if name not in sigs}
    exp = scenario.model.experiment
    units = {f"{r}": infos[r.component].units for refs in system.inputs.values() for r in refs}
    tables = table_signals(sources, routes, TimeGrid.of(exp.start, exp.stop, exp.step).points(),
                           scenario.where, units) if routes else {}
    return {name: tables[name] if name in tables else sigs[name] for name in system.inputs}
