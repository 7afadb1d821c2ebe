"""Run every case of a scenario and write its CSVs, metrics.json and figures.

Everything that can be checked before a run is checked for all cases first, so a typo in the last
case does not cost the user the first case's minutes. Results are written case by case and
atomically: a failed or interrupted case still leaves its rows (and the cases before it) on disk.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import disturbances, interrupts, saturation
from .atomic import atomic_write, check_target, write_text
from .checks import check_system, fmu_info, load_infos
from .engines import ENGINES, simulate_with
from .errors import BadInput
from .limits import run_memory_problem
from .master import RunResult, step_count
from .metrics import case_metrics
from .scenario import SIGNALS, Scenario
from .system import System, VarRef


@dataclass
class CaseRun:
    name: str
    result: RunResult
    metrics: dict[str, Any]
    csv: Path | None = None
    expect: str = "ok"  # the scenario's `expect` for the case: "unstable" demonstrates an instability

    @property
    def as_expected(self) -> bool:
        return self.result.status == self.expect or (self.result.ok and self.expect == "ok")


@dataclass
class ScenarioRun:
    scenario: str
    out_dir: Path
    cases: list[CaseRun] = field(default_factory=list)
    #: a signal ended the run (during a case, or between cases: then every written case is whole)
    interrupted: bool = False

    @property
    def status(self) -> str:
        """"ok" when every case ended as its scenario expects (an `expect: unstable` case that went
        unstable is ok); else the first unexpected status ("interrupted" always counts;
        "unexpected" for an `expect: unstable` case that ran to the end)."""
        for c in self.cases:
            if c.result.status == "interrupted" or not c.as_expected:
                return "unexpected" if c.result.ok else c.result.status
        return "interrupted" if self.interrupted else "ok"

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
        scenario.check_roles(case, infos)
        key = "record.variables" if scenario.model.cases[case].record is None else f"cases.{case}.record"
        for ref in scenario.record_variables(case):
            r = VarRef.parse(ref)
            if r.component not in infos:
                raise BadInput(f"{scenario.where}: {key}: no component named {r.component!r}")
            try:
                infos[r.component].variable(r.variable)
            except BadInput as exc:
                raise BadInput(f"{scenario.where}: {key}: {r.component}: {exc}") from None
        _check_memory(scenario, case)
        systems[case] = system
    return systems


def _check_memory(scenario: Scenario, case: str) -> None:
    """Refuse, before any signal or record is allocated, a case whose record would not fit."""
    m = scenario.model
    exp = m.experiment
    n_steps = step_count(exp.start, exp.stop, exp.step)
    stride = max(1, round((m.record.interval or exp.step) / exp.step))
    columns = len(scenario.record_variables(case)) + len(SIGNALS)
    problem = run_memory_problem(n_steps, stride, columns, disturbances.has_base_motion(m.disturbances))
    if problem:
        raise BadInput(f"{scenario.where}: record: {problem}")


def signal_grid(scenario: Scenario) -> np.ndarray:
    exp = scenario.model.experiment
    n = round((exp.stop - exp.start) / exp.step)
    return exp.start + np.arange(n + 1) * exp.step


def case_signals(scenario: Scenario, sources: dict[str, object]) -> dict[str, Any]:
    """The disturbance signals of the scenario's grid, as arrays or streams (`disturbances.evaluate_streams`:
    the same values as `disturbances.evaluate(sources, signal_grid(scenario), ...)`, less memory)."""
    exp = scenario.model.experiment
    n = round((exp.stop - exp.start) / exp.step)
    return disturbances.evaluate_streams(sources, exp.start, exp.step, n, scenario.where)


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


def run_scenario(scenario: Scenario, out_dir: Path, *, cases: list[str] | None = None,
                 progress: bool = True, plots: bool = True,
                 on_case: Callable[[CaseRun], None] | None = None,
                 step_timeout: float | None = None, engine: str = "ours") -> ScenarioRun:
    """Run the scenario's cases in order, writing results into `out_dir` as each case ends.

    `step_timeout` [s] (default: the scenario's `experiment.step_timeout`) arms the master's step
    watchdog: a step that does not complete in time writes this case's rows as a partial result and
    ends the process with exit code 1 (see pvi_cosim.watchdog). `engine` names the master
    (`pvi_cosim.engines`): "ours" or "libcosim" (no watchdog there)."""
    if engine not in ENGINES:
        raise BadInput(f"--engine: {engine!r} is not one of {', '.join(ENGINES)}")
    if engine != "ours" and (step_timeout is not None or scenario.model.experiment.step_timeout is not None):
        raise BadInput(f"{scenario.where}: step timeout: only our master has a step watchdog, not --engine {engine}")
    interrupts.checkpoint("setup")
    systems = prepare(scenario, cases)
    m = scenario.model
    sources = disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent)
    sigs = case_signals(scenario, sources)
    check_output_dir(out_dir, [*(f"{case}.csv" for case in systems), "metrics.json"])
    run = ScenarioRun(scenario.name, out_dir)
    timeout = step_timeout if step_timeout is not None else m.experiment.step_timeout

    def finish(case: str, result: RunResult, metrics: dict[str, Any]) -> CaseRun:
        expect = m.cases[case].expect
        if expect != "ok":
            metrics["expect"] = expect
        cr = CaseRun(case, result, metrics, write_csv(out_dir / f"{case}.csv", result), expect)
        run.cases.append(cr)
        write_json(out_dir / "metrics.json", run.metrics_doc())
        return cr

    # From a case's first step to its last file a signal only sets the flag (pvi_cosim.interrupts):
    # the case's files are always written whole, and the flag is checked before the next case.
    try:
        with interrupts.region("defer") as flag:
            for case, system in systems.items():
                if flag.set:
                    break

                def timed_out(partial: RunResult, case: str = case, system: System = system) -> None:
                    # Runs on the watchdog thread just before the process exits: keep it to writing files.
                    finish(case, partial, result_metrics(scenario, system, sources, partial))

                result, metrics = run_case(scenario, system, sources, sigs, progress=progress,
                                           record=scenario.record_variables(case), step_timeout=timeout,
                                           on_timeout=timed_out, engine=engine)
                interrupts.checkpoint("case-end")
                cr = finish(case, result, metrics)
                interrupts.checkpoint("case-written")
                if on_case:
                    on_case(cr)
            run.interrupted = flag.set
    except KeyboardInterrupt:
        run.interrupted = True  # the held-back signal, delivered as the region ended
    if plots and run.cases and not run.interrupted:
        from .plots import scenario_figures

        scenario_figures(run, scenario, out_dir)
    return run


def run_case(scenario: Scenario, system: System, sources: dict[str, object], sigs: dict[str, Any], *,
             progress: bool | Callable[[int, int], None] = False, record: list[str] | None = None,
             step_timeout: float | None = None, on_timeout: Callable[[RunResult], None] | None = None,
             engine: str = "ours") -> tuple[RunResult, dict[str, Any]]:
    """Simulate one prepared case (`prepare`) on the signals `sigs` of `sources`; its result and metrics.

    `record`: the variables to record (`Scenario.record_variables(case)`; default `record.variables`).
    `step_timeout`, `on_timeout`: the master's step watchdog (see `pvi_cosim.watchdog`; ours only).
    `engine`: the master (`pvi_cosim.engines`).
    """
    m = scenario.model
    watchdog = {"step_timeout": step_timeout, "on_timeout": on_timeout} if engine == "ours" else {}
    result = simulate_with(engine, system, start=m.experiment.start, stop=m.experiment.stop, step=m.experiment.step,
                           algorithm=m.experiment.algorithm, signals=sigs,
                           record=list(m.record.variables) if record is None else record,
                           output_interval=m.record.interval, limits=dict(m.limits), progress=progress,
                           **watchdog)
    result = saturation.check(result, m.saturation)
    return result, result_metrics(scenario, system, sources, result)


def result_metrics(scenario: Scenario, system: System, sources: dict[str, object],
                   result: RunResult) -> dict[str, Any]:
    """metrics.json entry of one case's (possibly partial) result."""
    m = scenario.model
    tde_ref = m.analysis.tde
    enabled = tde_ref is not None and bool(param_value(system, "controller.enabled", False)) \
        and tde_ref.hhat in result.columns
    metrics = case_metrics(
        result, m.analysis, force_time=disturbances.first_force_time(sources),
        has_base=disturbances.has_base_motion(m.disturbances),
        controller_params={tde_ref.mbar_p.partition(".")[2]: param_value(system, tde_ref.mbar_p, 0.04)}
        if tde_ref else None,
        tde_enabled=enabled)
    exp = m.experiment
    n_steps = step_count(exp.start, exp.stop, exp.step)
    stride = max(1, round((m.record.interval or exp.step) / exp.step))
    metrics.update(_completion(result, n_steps // stride + 1))
    return metrics


def _completion(result: RunResult, full_rows: int) -> dict[str, Any]:
    """How far a case got: `partial` is true when the rows end before the stop time (failed, unstable or
    interrupted runs), so a reader of metrics.json never mistakes a cut-off record for a full one. A
    run reclassified unstable after it ran to the end (`saturation`) is not partial."""
    out: dict[str, Any] = {"partial": int(len(result.time)) < full_rows, "rows": int(len(result.time))}
    if len(result.time):
        out["last_time"] = float(result.time[-1])
    if result.message:
        out["message"] = result.message
    if not result.ok:
        if result.failed_at is not None:
            out["stopped_at"] = float(result.failed_at)
        if result.error is not None and getattr(result.error, "component", None):
            out["component"] = result.error.component
    return out


def check_output_dir(out_dir: Path, files: list[str] = ()) -> None:
    """Create `out_dir` and prove it writable before any case runs (not after minutes of work);
    refuse result names there that are not regular files (a FIFO, a device, a folder)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as exc:
        raise BadInput(f"--out {out_dir}: cannot write results there ({exc.strerror or exc})") from None
    for name in files:
        check_target(out_dir / name)


def write_csv(path: Path, result: RunResult) -> Path:
    """Write time + columns atomically (a reader never sees a half-written file)."""
    names = ["time", *result.columns]
    data = np.column_stack([result.time, *result.columns.values()]) if len(result.time) else \
        np.zeros((0, len(names)))
    return atomic_write(path, lambda fh: np.savetxt(fh, data, delimiter=",", header=",".join(names),
                                                    comments="", fmt="%.17g"))


def write_json(path: Path, doc: dict[str, Any]) -> Path:
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    return write_text(path, text)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a case CSV written by `write_csv` back into {column name: values}."""
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
