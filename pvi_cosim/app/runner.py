"""Run every case of a scenario and write its CSVs, metrics.json and figures.

Everything that can be checked before a run is checked for all cases first, so a typo in the last
case does not cost the user the first case's minutes. Results are written case by case and
atomically: a failed or interrupted case still leaves its rows (and the cases before it) on disk.

The folder holds one run's results: an earlier run's files move into `previous/` before the first
case starts (`pvi_cosim.io.run_record`), and run.json records this run (scenario as run, overrides,
versions, FMUs and their sha256, times, each case's status and files) as each case ends.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from pvi_cosim import engines
from pvi_cosim.analysis import saturation
from pvi_cosim.analysis.metrics import case_metrics
from pvi_cosim.app import feedback
from pvi_cosim.core import interrupts
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.results import CaseRun, RunResult, ScenarioRun
from pvi_cosim.core.system import System
from pvi_cosim.core.timegrid import TimeGrid, stride
from pvi_cosim.cosim.case_files import case_files, remove_rows
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.io.atomic import OutputLock, check_output_dir, refuse_inputs, write_csv, write_json
from pvi_cosim.io.result_formats import FORMATS, ResultFiles
from pvi_cosim.io.run_record import RunRecord, fmu_entries, now, retire_previous, sha256
from pvi_cosim.scenario.prepare import case_signals, param_value, prepare, routed_signals
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances


def run_scenario(scenario: Scenario, out_dir: Path | str, *, cases: list[str] | None = None,
                 progress: bool = True, plots: bool = True,
                 on_case: Callable[[CaseRun], None] | None = None,
                 step_timeout: float | None = None, engine: str = "ours", fmu_log: bool = False,
                 formats: tuple[str, ...] | None = None, command: str = "run") -> ScenarioRun:
    """Run the scenario's cases in order, writing results into `out_dir` as each case ends.

    `step_timeout` [s] (default: the scenario's `experiment.step_timeout`) arms the master's step
    watchdog: a step that does not complete in time writes this case's rows as a partial result and
    ends the process with exit code 1 (see pvi_cosim.cosim.watchdog). `engine` names the master
    (`pvi_cosim.engines`): "ours" or "libcosim" (no watchdog there). `fmu_log` switches every
    FMU's logging on (else the scenario's `fmu_logging` decides; default off). `formats`: the result files
    (`pvi_cosim.io.result_formats.FORMATS`; default the scenario's `record.formats`, else csv).
    `progress` also prints a header and one line per case as it ends (stdout). `command` names the
    command in run.json ("run", "report")."""
    if not engines.get(engine).capabilities.watchdog and (
            step_timeout is not None or scenario.model.experiment.step_timeout is not None):
        raise BadInput(f"{scenario.where}: step timeout: only our master has a step watchdog, not --engine {engine}")
    out_dir = Path(out_dir).absolute()  # before any FMU is loaded: an FMU's chdir() moves nothing
    interrupts.checkpoint("setup")
    systems = prepare(scenario, cases)
    m = scenario.model
    sources = disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent)
    sigs = case_signals(scenario, sources)
    for system in systems.values():  # table columns against their inputs, for every case up front
        routed_signals(scenario, system, sources, sigs)
    check_output_dir(out_dir, [*(f"{case}.csv" for case in systems), "metrics.json"])
    refuse_inputs([out_dir / f"{case}.csv" for case in systems] + [out_dir / "metrics.json"],
                  [scenario.path, *(c.fmu for s in systems.values() for c in s.components),
                   *(getattr(src, "path", None) for src in sources.values())])
    lock = OutputLock(out_dir)  # held until the run ends: a second run into this folder is refused
    try:
        return _run_cases(scenario, out_dir, systems, sources, sigs, cases=cases, progress=progress, plots=plots,
                          on_case=on_case, step_timeout=step_timeout, engine=engine, fmu_log=fmu_log,
                          formats=formats, command=command)
    finally:
        lock.release()


def _run_cases(scenario: Scenario, out_dir: Path, systems: dict[str, System], sources: dict[str, object],
               sigs: dict[str, Any], *, cases: list[str] | None, progress: bool, plots: bool,
               on_case: Callable[[CaseRun], None] | None, step_timeout: float | None, engine: str,
               fmu_log: bool, formats: tuple[str, ...] | None, command: str) -> ScenarioRun:
    m = scenario.model
    run = ScenarioRun(scenario.name, out_dir)
    timeout = step_timeout if step_timeout is not None else m.experiment.step_timeout
    formats = formats or tuple(m.record.formats or ("csv",))
    previous = retire_previous(out_dir, result_names(scenario))
    record = _record(scenario, out_dir, systems, engine=engine, formats=formats, command=command,
                     previous=previous)
    files = ResultFiles(out_dir, scenario.name, formats)
    if progress:
        print(feedback.header_line(scenario.name, list(systems), m.experiment.stop, out_dir), flush=True)
    started: dict[str, str] = {}

    def finish(case: str, result: RunResult, metrics: dict[str, Any]) -> CaseRun:
        expect = m.cases[case].expect
        if expect != "ok":
            metrics["expect"] = expect
        csv = write_csv(out_dir / f"{case}.csv", result) if "csv" in formats else None
        written = files.write(case, result.time, result.columns, systems[case])
        cr = CaseRun(case, result, metrics, csv, expect)
        run.cases.append(cr)
        write_json(out_dir / "metrics.json", run.metrics_doc())
        record.add_files([*([csv] if csv else []), *written, out_dir / "metrics.json"])
        record.case(case, status=result.status, expect=expect, as_expected=cr.as_expected,
                    started=started.get(case), ended=now(), wall_time_s=round(result.wall_time_s, 3),
                    rows=metrics.get("rows"), partial=metrics.get("partial"), message=result.message,
                    files=[p.name for p in (*([csv] if csv else []), *written)])
        record.set(status="running")
        record.write()
        return cr

    # From a case's first step to its last file a signal only sets the flag (pvi_cosim.core.interrupts):
    # the case's files are always written whole, and the flag is checked before the next case.
    try:
        with interrupts.region("defer") as flag:
            for case, system in systems.items():
                if flag.set:
                    break

                def timed_out(partial: RunResult, case: str = case, system: System = system) -> None:
                    # Runs on the watchdog thread just before the process exits: keep it to writing files.
                    finish(case, partial, result_metrics(scenario, system, sources, partial, case))
                    record.finish("failed")

                started[case] = now()
                bar = feedback.case_bar(case, len(started), len(systems)) if progress is True else progress
                done: list[CaseRun] = []

                def early(result: RunResult, case: str = case, system: System = system,
                          done: list[CaseRun] = done) -> None:
                    # The master's last step is done, its FMUs not yet terminated (cosim.case_files).
                    result = saturation.check(result, m.saturation)
                    interrupts.checkpoint("case-end")
                    done.append(finish(case, result, result_metrics(scenario, system, sources, result, case)))

                rows = out_dir / f"{case}.partial.npy"
                try:
                    with case_files(rows, early):
                        result, metrics = run_case(scenario, system, sources, sigs, progress=bar,
                                                   record=scenario.record_variables(case), step_timeout=timeout,
                                                   on_timeout=timed_out, engine=engine, fmu_log=fmu_log,
                                                   case=case)
                    if not done:  # the engine did not deliver early (set-up failed, another master)
                        interrupts.checkpoint("case-end")
                        done.append(finish(case, result, metrics))
                finally:
                    remove_rows(rows)
                cr = done[0]
                if progress:
                    print(feedback.case_line(cr, cr.result.wall_time_s), flush=True)
                interrupts.checkpoint("case-written")
                if on_case:
                    on_case(cr)
            run.interrupted = flag.set
    except KeyboardInterrupt:
        run.interrupted = True  # the held-back signal, delivered as the region ended
    try:
        if plots and run.cases and not run.interrupted:
            from pvi_cosim.app.plots import scenario_figures

            record.add_files(scenario_figures(run, scenario, out_dir))
    finally:
        record.set(not_run=[c for c in systems if c not in {cr.name for cr in run.cases}])
        try:
            record.finish(run.status)
        except KeyboardInterrupt:
            run.interrupted = True  # a held-back signal, delivered again as the record's write ended
    return run


def result_names(scenario: Scenario) -> list[str]:
    """Every file name a run of `scenario` may write into its folder (all its cases, every format):
    what moves into previous/ when no earlier run.json lists the files."""
    names = ["metrics.json", "response.png", "transmissibility.png", "variables.png",
             f"{scenario.name}.mf4"]
    for case in scenario.cases:
        names += [f"{case}.{fmt}" for fmt in FORMATS if fmt != "mf4"]
    return names


def _record(scenario: Scenario, out_dir: Path, systems: dict[str, System], *, engine: str,
            formats: tuple[str, ...], command: str, previous: Path | None) -> RunRecord:
    """run.json of this run; first written with the first case's files (a folder never holds a record
    of a run that wrote nothing), then after every case and at the end."""
    fmus = {case: {c.name: str(Path(c.fmu).resolve()) for c in system.components}
            for case, system in systems.items()}
    record = RunRecord(
        command, out_dir,
        scenario={"file": str(scenario.path.resolve()), "sha256": sha256(scenario.path), "name": scenario.name,
                  "overrides": list(getattr(scenario, "overrides", [])),
                  "resolved": scenario.model.model_dump(mode="json")},
        cases_requested=list(systems), engine=engine, formats=list(formats),
        fmus=fmu_entries(Path(p) for comps in fmus.values() for p in comps.values()), case_fmus=fmus,
        previous=None if previous is None else previous.name + "/")
    return record


def run_case(scenario: Scenario, system: System, sources: dict[str, object], sigs: dict[str, Any], *,
             progress: bool | Callable[[int, int], None] = False, record: list[str] | None = None,
             step_timeout: float | None = None, on_timeout: Callable[[RunResult], None] | None = None,
             engine: str = "ours", fmu_log: bool = False,
             case: str | None = None) -> tuple[RunResult, dict[str, Any]]:
    """Simulate one prepared case (`prepare`) on the signals `sigs` of `sources`; its result and metrics.

    `record`: the variables to record (`Scenario.record_variables(case)`; default `record.variables`).
    `step_timeout`, `on_timeout`: the master's step watchdog (see `pvi_cosim.cosim.watchdog`; ours only).
    `engine`: the master (`pvi_cosim.engines`). `case`: whose `map:`s resolve the analysis inputs.
    """
    m = scenario.model
    chosen = engines.get(engine)
    logging = {c.name: True for c in system.components} if fmu_log else scenario.fmu_logging()
    if not chosen.capabilities.general and (m.experiment.tolerance is not None or any(logging.values())):
        raise BadInput(f"{scenario.where}: experiment.tolerance / fmu_logging: only our master passes them "
                       f"to the FMUs, not --engine {engine}")
    options = RunOptions(
        stop=m.experiment.stop, start=m.experiment.start, step=m.experiment.step, algorithm=m.experiment.algorithm,
        signals=routed_signals(scenario, system, sources, sigs),
        record=list(m.record.variables) if record is None else record, output_interval=m.record.interval,
        limits=dict(m.limits), progress=progress, tolerance=m.experiment.tolerance,
        fmu_logging=logging if chosen.capabilities.general else False,
        step_timeout=step_timeout if chosen.capabilities.watchdog else None,
        on_timeout=on_timeout if chosen.capabilities.watchdog else None)
    result = chosen.simulate(system, options)
    result = saturation.check(result, m.saturation)
    return result, result_metrics(scenario, system, sources, result, case)


def result_metrics(scenario: Scenario, system: System, sources: dict[str, object],
                   result: RunResult, case: str | None = None) -> dict[str, Any]:
    """metrics.json entry of one case's (possibly partial) result; the analysis inputs resolved through
    `case`'s maps (None: the components' own)."""
    m = scenario.model
    tde_ref = scenario.analysis(case).tde
    enabled = tde_ref is not None and bool(param_value(system, "controller.enabled", False)) \
        and tde_ref.hhat in result.columns
    metrics = case_metrics(
        result, scenario.analysis(case), force_time=disturbances.first_force_time(sources),
        has_base=disturbances.has_base_motion(m.disturbances),
        controller_params={tde_ref.mbar_p.partition(".")[2]: param_value(system, tde_ref.mbar_p, 0.04)}
        if tde_ref else None,
        tde_enabled=enabled)
    exp = m.experiment
    rows = TimeGrid.of(exp.start, exp.stop, exp.step).n_steps // stride(m.record.interval, exp.step) + 1
    metrics.update(_completion(result, rows))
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


