"""Run every case of a scenario and write its CSVs, metrics.json and figures.

Everything that can be checked before a run is checked for all cases first, so a typo in the last
case does not cost the user the first case's minutes. Results are written case by case and
atomically: a failed or interrupted case still leaves its rows (and the cases before it) on disk.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import disturbances
from .checks import check_system, fmu_info, load_infos
from .engines import ENGINES, simulate_with
from .errors import BadInput
from .master import RunResult
from .metrics import case_metrics
from .scenario import Scenario
from .system import System, VarRef


@dataclass
class CaseRun:
    name: str
    result: RunResult
    metrics: dict[str, Any]
    csv: Path | None = None


@dataclass
class ScenarioRun:
    scenario: str
    out_dir: Path
    cases: list[CaseRun] = field(default_factory=list)

    @property
    def status(self) -> str:
        for c in self.cases:
            if not c.result.ok:
                return c.result.status
        return "ok"

    def metrics_doc(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "cases": {c.name: c.metrics for c in self.cases}}


def prepare(scenario: Scenario, cases: list[str] | None = None) -> dict[str, System]:
    """Validate and resolve every case's system against its FMUs' model descriptions."""
    names = cases or scenario.cases
    systems: dict[str, System] = {}
    for case in names:
        system = scenario.system(case)
        infos = load_infos(system)
        check_system(system, infos, where=scenario.where)
        for ref in scenario.model.record.variables:
            r = VarRef.parse(ref)
            if r.component not in infos:
                raise BadInput(f"{scenario.where}: record.variables: no component named {r.component!r}")
            try:
                infos[r.component].variable(r.variable)
            except BadInput as exc:
                raise BadInput(f"{scenario.where}: record.variables: {r.component}: {exc}") from None
        systems[case] = system
    return systems


def signal_grid(scenario: Scenario) -> np.ndarray:
    exp = scenario.model.experiment
    n = round((exp.stop - exp.start) / exp.step)
    return exp.start + np.arange(n + 1) * exp.step


def _param(system: System, ref: str, default: Any = None) -> Any:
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


def run_scenario(scenario: Scenario, out_dir: Path, *, cases: list[str] | None = None,
                 progress: bool = True, plots: bool = True,
                 on_case: Callable[[CaseRun], None] | None = None, engine: str = "ours") -> ScenarioRun:
    """Run the scenario's cases in order, writing results into `out_dir` as each case ends.

    `engine` names the master (`pvi_cosim.engines`): "ours" or "libcosim".
    """
    if engine not in ENGINES:
        raise BadInput(f"--engine: {engine!r} is not one of {', '.join(ENGINES)}")
    systems = prepare(scenario, cases)
    m = scenario.model
    t = signal_grid(scenario)
    sources = disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent)
    sigs = disturbances.evaluate(sources, t, scenario.where)
    out_dir.mkdir(parents=True, exist_ok=True)
    run = ScenarioRun(scenario.name, out_dir)
    record = list(m.record.variables)
    for case, system in systems.items():
        result = simulate_with(engine, system, start=m.experiment.start, stop=m.experiment.stop, step=m.experiment.step,
                          algorithm=m.experiment.algorithm, signals=sigs,
                          record=record, output_interval=m.record.interval,
                          limits=dict(m.limits), progress=progress)
        tde_ref = m.analysis.tde
        enabled = tde_ref is not None and bool(_param(system, "controller.enabled", False)) \
            and tde_ref.hhat in result.columns
        metrics = case_metrics(
            result, m.analysis, force_time=disturbances.first_force_time(sources),
            has_base=disturbances.has_base_motion(m.disturbances),
            controller_params={"Mbar_p": _param(system, tde_ref.mbar_p, 0.04)} if tde_ref else None,
            tde_enabled=enabled)
        if result.message:
            metrics["message"] = result.message
        cr = CaseRun(case, result, metrics, write_csv(out_dir / f"{case}.csv", result))
        run.cases.append(cr)
        write_json(out_dir / "metrics.json", run.metrics_doc())
        if on_case:
            on_case(cr)
        if result.status == "interrupted":
            break
    if plots and run.cases:
        from .plots import scenario_figures

        scenario_figures(run, scenario, out_dir)
    return run


def write_csv(path: Path, result: RunResult) -> Path:
    """Write time + columns atomically (a reader never sees a half-written file)."""
    names = ["time", *result.columns]
    data = np.column_stack([result.time, *result.columns.values()]) if len(result.time) else \
        np.zeros((0, len(names)))
    tmp = path.with_name(f".{path.name}.partial")
    np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    os.replace(tmp, path)
    return path


def write_json(path: Path, doc: dict[str, Any]) -> Path:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)
    return path


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a case CSV written by `write_csv` back into {column name: values}."""
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
