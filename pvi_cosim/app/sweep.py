"""Run a sweep's points on dask.distributed and collect one table of parameters, metrics and status.

The client validates every point and builds the FMUs (once, under the build cache's lock) before
anything is submitted. Each task (`run_point`) loads the base scenario with the point's overrides,
instantiates its own FMUs in its worker process and returns metrics only (time series on request).
The client stores each finished point as `points/<key>.json` the moment it arrives, so an
interrupted sweep resumes: a rerun skips every point whose key is already stored with a final
status. Workers must see the same paths as the client (a LocalCluster, or a cluster on a shared
filesystem with pvi-cosim installed).
"""

from __future__ import annotations

__all__ = ["FINAL_STATUSES", "METRIC_ORDER", "SweepRun", "dask_client", "measure_speedup", "read_table",
           "run_point", "run_sweep", "tail_metrics"]

import json
import os
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.app.sweep_cluster import TlsFiles, client_security, dask_client, scheduler_address, silence_dask
from pvi_cosim.app.sweep_table import METRIC_ORDER, PointStore, finite, read_table, write_table
from pvi_cosim.app.sweepfile import Point, Sweep
from pvi_cosim.core.errors import BadInput, PviCosimError
from pvi_cosim.io.atomic import check_output_dir, write_text

#: Statuses of a point that a rerun keeps; "error" (a worker died, an unexpected exception) reruns.
FINAL_STATUSES = ("ok", "failed", "unstable")



# -- the task a worker runs ----------------------------------------------------------------------


def run_point(scenario_path: str, overrides: list[str], case: str, stability: dict[str, Any],
              keep_series: bool = False, timeout_file: str | None = None) -> dict[str, Any]:
    """Run one case of a scenario with `--set` overrides; never raises (the outcome is in "status").

    Returns {"status", "reason", "metrics", "wall_time_s", "sim_wall_time_s", "worker"} (plus
    "series": {column: array} with keep_series). Runs in a dask worker or in-process alike.

    The scenario's `experiment.step_timeout` arms the master's step watchdog, which ends the process
    when a step hangs (a call into an FMU cannot be abandoned). With `timeout_file`, the watchdog
    first writes the point's outcome ("failed", the watchdog's message) there; dask then re-runs the
    task on a restarted worker, and this function returns that outcome at once instead of hanging again.
    """
    if timeout_file is not None and os.path.isfile(timeout_file):
        try:
            return dict(json.loads(Path(timeout_file).read_text()), wall_time_s=0.0)
        except (OSError, ValueError):
            pass  # unreadable: run the point again
    from pvi_cosim.app.runner import run_case
    from pvi_cosim.scenario.prepare import case_signals, prepare
    from pvi_cosim.scenario.schema import Scenario
    from pvi_cosim.signals import disturbances

    t0 = time.perf_counter()
    out: dict[str, Any] = {"status": "error", "reason": None, "metrics": {}, "sim_wall_time_s": None,
                           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    try:
        scenario = Scenario.from_doc(_scenario_doc(Path(scenario_path)), Path(scenario_path), overrides)
        system = prepare(scenario, [case])[case]
        sources = disturbances.build_sources(scenario.model.disturbances, scenario.where, scenario.path.parent)
        sigs = case_signals(scenario, sources)
        timeout = scenario.model.experiment.step_timeout
        hook = None if timeout is None or timeout_file is None else _timeout_hook(timeout_file, out, t0)
        result, metrics = run_case(scenario, system, sources, sigs, record=scenario.record_variables(case),
                                   case=case, step_timeout=timeout, on_timeout=hook)
        metrics.pop("status", None)
        metrics.pop("message", None)
        metrics.update(tail_metrics(result.time, result.columns, result.status, stability))
        out.update(status=result.status, reason=_reason(result.message, result.log), metrics=metrics,
                   sim_wall_time_s=result.wall_time_s)
        if keep_series:
            out["series"] = {"time": result.time, **result.columns}
    except BadInput as exc:
        out.update(status="bad_input", reason=str(exc))
    except PviCosimError as exc:
        out.update(status="failed", reason=str(exc))
    except Exception as exc:  # noqa: BLE001 - a point's crash must be recorded, not end the sweep
        out.update(status="error", reason=f"{type(exc).__name__}: {exc}")
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def _timeout_hook(path: str, out: dict[str, Any], t0: float) -> Any:
    def timed_out(partial: Any) -> None:
        doc = dict(out, status="failed", reason=partial.message, metrics={}, timed_out=True,
                   wall_time_s=time.perf_counter() - t0)
        write_text(Path(path), json.dumps(doc, allow_nan=False) + "\n")

    return timed_out


def _reason(message: str | None, log: dict[str, list[str]]) -> str | None:
    """The run's message, plus the last error an FMU logged if the message does not carry one.

    pythonfmu FMUs may log through another instance's callback (seen: the plant's "invalid
    parameters" arrived in the controller's log), so every component's log is searched.
    """
    if message is None or "FMU log:" in message:
        return message
    errors = [line for lines in log.values() for line in lines if line.startswith(("[error]", "[fatal]"))]
    return f"{message.rstrip('.')}; FMU log: {errors[0]}" if errors else message


_DOCS: dict[tuple[str, int, int], dict[str, Any]] = {}


def _scenario_doc(path: Path) -> dict[str, Any]:
    # A worker runs many points of one base scenario: parse its YAML (pure-Python, ~20 ms) once per version.
    from pvi_cosim.scenario.schema import load_scenario_doc

    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    if key not in _DOCS:
        _DOCS.clear()
        _DOCS[key] = load_scenario_doc(path)
    return _DOCS[key]


def tail_metrics(t: np.ndarray, columns: dict[str, np.ndarray], status: str,
                 stability: dict[str, Any]) -> dict[str, Any]:
    """How often `stability.signal` sits at its limit over the last `tail` of a finished run.

    The runner's metrics cannot tell a loop beyond the upper M̄' limit: the valve chatters at ±10 V
    near the Nyquist frequency while the payload acceleration stays a few LSB and "settles". An
    unstable sampled loop ends in such a saturated limit cycle (docs/stability.md), so a valve at
    its limit more than `max_saturation` of the tail is recorded as limit_cycle = True.
    """
    sig = columns.get(stability["signal"])
    if status != "ok" or sig is None or len(sig) < 4:
        return {"tail_saturation": None, "tail_rms": None, "limit_cycle": None}
    n = max(1, int(round(len(sig) * stability["tail"])))
    tail = np.asarray(sig[-n:], dtype=float)
    sat = float(np.mean(np.abs(tail) >= stability["limit"] * (1 - 1e-9)))
    return {"tail_saturation": sat, "tail_rms": float(np.sqrt(np.mean(tail * tail))),
            "limit_cycle": bool(sat > stability["max_saturation"])}


# -- the sweep -------------------------------------------------------------------------------------


@dataclass
class SweepRun:
    """What `run_sweep` did: `rows` (one per point, as in the table), how many points ran now.

    `lost`: the one-line reason when the scheduler went away mid-sweep (the stored points are kept).
    """

    sweep: str
    out_dir: Path
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    interrupted: bool = False
    files: list[Path] = field(default_factory=list)
    wall_time_s: float = 0.0
    retried: int = 0
    lost: str | None = None
    peak_rss_mb: float = 0.0  # this (the client's) process, at the end

    def counts(self) -> dict[str, int]:
        return dict(Counter(r["status"] for r in self.rows))


@dataclass
class _Progress:
    """What `_run_points` did: points stored, points dask re-ran after their worker died, why it stopped."""

    stored: int = 0
    retried: int = 0
    interrupted: bool = False
    lost: str | None = None


def run_sweep(sweep: Sweep, out_dir: Path, *, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, keep_series: bool = False, plots: bool = True,
              client: Any = None, connect_timeout: float = 30.0, dashboard: bool = False,
              tls: TlsFiles | None = None) -> SweepRun:
    """Run every point of `sweep` not yet stored in `out_dir`, then write the table and figures.

    `client`: an existing dask Client to use (else one is made by `dask_client`). Writes
    `out_dir/points/<key>.json` per point, `sweep.parquet`, `sweep.csv`, the figures, and with
    keep_series `series/<key>.csv`. Ctrl-C stops submitting, keeps what finished and returns with
    interrupted = True; a scheduler that goes away returns with `lost` set. `connect_timeout` [s]
    bounds connecting to `scheduler`, `tls` its certificates; `dashboard` starts the local
    cluster's dashboard (on 127.0.0.1; off by default).
    """
    t0 = time.perf_counter()
    if scheduler is not None and workers is not None:
        raise BadInput("--workers: sizes the local cluster; an existing cluster (--scheduler) has its own")
    if workers is not None and workers < 1:
        raise BadInput(f"--workers: must be at least 1, got {workers}")
    if scheduler is not None and client is None:  # a wrong address fails before the points are checked
        client_security(scheduler_address(scheduler), tls)
    points = sweep.points()
    sweep.check_points(points)  # also builds the FMUs here, once, before any worker needs them
    check_output_dir(out_dir, ["sweep.parquet", "sweep.csv"])
    from pvi_cosim.app.records import finish_sweep_record, sweep_record

    # A sweep folder accumulates points by their key (a rerun resumes), so nothing moves to previous/.
    record = sweep_record(sweep, out_dir)
    store = PointStore(out_dir / "points")
    series_dir = out_dir / "series"
    stored = store.statuses({p.key for p in points})

    def finished(p: Point) -> bool:
        if stored.get(p.key) not in FINAL_STATUSES:
            return False
        return not keep_series or (series_dir / f"{p.key}.csv").is_file()

    todo: dict[str, Point] = {}
    for p in points:
        if not finished(p) and p.key not in todo:
            todo[p.key] = p
    skipped = len({p.key for p in points}) - len(todo)
    done = _Progress()
    if todo:
        job = _Job(sweep, todo, store, series_dir, keep_series, progress, skipped, len(todo) + skipped)
        if client is not None:
            done = job.run(client)
        else:
            n = None if scheduler is not None else min(workers or (os.cpu_count() or 1), len(todo))
            with dask_client(scheduler, n, connect_timeout=connect_timeout, dashboard=dashboard, tls=tls) as c:
                done = job.run(c)
    run = SweepRun(sweep.name, out_dir, [], ran=done.stored, skipped=skipped, interrupted=done.interrupted,
                   retried=done.retried, lost=done.lost)
    run.files += write_table(sweep, points, store, out_dir)
    run.rows = read_table(out_dir / "sweep.parquet")
    if plots:
        from pvi_cosim.app.sweep_plots import sweep_figures

        run.files += sweep_figures(sweep, run.rows, out_dir)
    run.wall_time_s = time.perf_counter() - t0
    run.peak_rss_mb = _peak_rss_mb()
    finish_sweep_record(record, run.rows, run.files, interrupted=done.interrupted, final=FINAL_STATUSES)
    return run


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


@dataclass
class _Job:
    """The points to run now and where their results go."""

    sweep: Sweep
    todo: dict[str, Point]
    store: PointStore
    series_dir: Path
    keep_series: bool
    progress: bool
    initial: int
    total: int

    def run(self, client: Any) -> _Progress:
        """Submit every point, store each result as it arrives."""
        from distributed import as_completed
        from tqdm import tqdm

        stability = self.sweep.model.stability.model_dump()
        path = str(self.sweep.scenario_path.resolve())
        futures = {}
        for key, p in self.todo.items():
            # The dask key is the point's: two clients asking the same cluster for one point share its run.
            fut = client.submit(run_point, path, list(p.overrides), self.sweep.case, stability, self.keep_series,
                                str(self.store.timeout_path(key).resolve()),
                                key=f"pvi-point-{key}{'-series' if self.keep_series else ''}")
            futures[fut.key] = (fut, p)
        counts: Counter[str] = Counter()
        done = _Progress()
        bar = tqdm(total=self.total, initial=self.initial, unit="run", desc=self.sweep.name,
                   disable=not self.progress, dynamic_ncols=True, smoothing=0.1)
        # as_completed takes its event loop from the *default* client unless told: a client made for
        # --scheduler is not the default one ("No clients found", issue #27).
        pending = as_completed([f for f, _ in futures.values()], loop=client.loop)
        try:
            for batch in pending.batches():
                retries = _retries(client, [f.key for f in batch])
                for fut in batch:
                    _, p = futures[fut.key]
                    res = self._outcome(client, fut)
                    if res is None:
                        silence_dask()
                        done.lost = _lost_message(client, done.stored + self.initial, self.total,
                                                  self.store.folder)
                        break
                    res["retries"] = retries.get(fut.key, 0)
                    fut.release()
                    self._store(p, res)
                    done.stored += 1
                    done.retried += res["retries"] > 0
                    counts[res["status"]] += 1
                    bar.update(1)
                    bar.set_postfix_str(" ".join(f"{k}={v}" for k, v in sorted(counts.items())), refresh=False)
                if done.lost is not None:
                    break
        except KeyboardInterrupt:
            client.cancel([f for f, _ in futures.values()])
            done.interrupted = True
        finally:
            bar.close()
        return done

    def _outcome(self, client: Any, fut: Any) -> dict[str, Any] | None:
        """The point's result; None when its future was cancelled because the scheduler went away."""
        try:
            return dict(fut.result())
        except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the point is recorded as an error
            if fut.status == "cancelled" and client.status != "running":
                return None
            return {"status": "error", "reason": f"{type(exc).__name__}: {exc}", "metrics": {},
                    "wall_time_s": None, "sim_wall_time_s": None, "worker": None}

    def _store(self, p: Point, res: dict[str, Any]) -> None:
        series = res.pop("series", None)
        if series is not None:
            _write_series(self.series_dir / f"{p.key}.csv", series)
        doc = {"key": p.key, "sweep": self.sweep.name, "index": p.index, "values": p.values,
               "overrides": list(p.overrides), **finite(res),
               "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        self.store.write(doc)


def _suspicious(keys: list[str], dask_scheduler: Any = None) -> dict[str, int]:
    # Runs on the scheduler: how often each task was running on a worker that died (dask re-runs it
    # up to distributed.scheduler.allowed-failures times, then raises KilledWorker).
    tasks = dask_scheduler.tasks
    return {k: tasks[k].suspicious for k in keys if k in tasks}


def _retries(client: Any, keys: list[str]) -> dict[str, int]:
    try:
        return dict(client.run_on_scheduler(_suspicious, keys))
    except Exception:  # noqa: BLE001 - the scheduler is gone: the futures say so next
        return {}


def _lost_message(client: Any, stored: int, total: int, folder: Path) -> str:
    address = getattr(client.scheduler, "address", None) or "the scheduler"
    return (f"--scheduler {address}: the scheduler went away with {total - stored} of {total} points not run; "
            f"the {stored} finished points are kept in {folder} and the same command runs the rest")


def _write_series(path: Path, series: dict[str, np.ndarray]) -> None:
    from pvi_cosim.core.results import RunResult
    from pvi_cosim.io.atomic import write_csv

    path.parent.mkdir(parents=True, exist_ok=True)
    cols = {k: np.asarray(v, dtype=float) for k, v in series.items() if k != "time"}
    write_csv(path, RunResult(time=np.asarray(series["time"], dtype=float), columns=cols))


# -- benchmark -------------------------------------------------------------------------------------


def _warm() -> int:
    # Imports the simulation stack in a worker so the timed tasks do not pay for it.
    from pvi_cosim.app import runner  # noqa: F401
    from pvi_cosim.signals import disturbances  # noqa: F401

    return os.getpid()


def _spin(n: int) -> float:
    x = 0.0
    for i in range(n):
        x += (i % 7) * 0.5
    return x


def reference_speedup(workers: int = 2, n: int = 10_000_000) -> float:
    """Speed-up of `workers` processes over one on a fixed pure-Python loop (no dask, no FMU): what
    the machine offers at the moment (below `workers` when other processes share the cores)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers) as pool:
        list(pool.map(_spin, [1000] * workers))  # start the processes before timing
        t0 = time.perf_counter()
        for _ in range(workers):
            _spin(n)
        serial = time.perf_counter() - t0
        t0 = time.perf_counter()
        list(pool.map(_spin, [n] * workers))
        parallel = time.perf_counter() - t0
    return serial / parallel


def measure_speedup(n_runs: int = 40, workers: int = 2, stop: float = 8.0, repeats: int = 1) -> dict[str, Any]:
    """Wall time of `n_runs` hammer-scenario TDC runs (`stop` s simulated each, M̄' spread over the
    stable range) serially in this process vs. on a LocalCluster of `workers` processes.

    Cluster start-up (processes, imports, one warm-up run per worker) is reported as startup_s and
    excluded from parallel_s; the serial loop likewise gets one untimed warm-up run. Both sides run
    the same `run_point` and return metrics only. With repeats > 1 the serial and parallel batches
    alternate and serial_s / parallel_s are the fastest of each (the least disturbed on a shared
    machine; every time is in serial_runs_s / parallel_runs_s). `reference_speedup` (a plain CPU
    loop, measured just before) says how much parallelism the machine gave at the time.
    """
    from pvi_cosim.core import resources
    from pvi_cosim.toolchain.build import build_all

    if n_runs < 1 or workers < 1 or repeats < 1:
        raise BadInput("measure_speedup: n_runs, workers and repeats must be at least 1")
    build_all()
    path = str(resources.scenarios_dir() / "hammer.yaml")
    stability = {"signal": "controller.V_valve", "limit": 10.0, "tail": 0.25, "max_saturation": 0.15}
    tasks = [[f"experiment.stop={stop!r}", "disturbances.blow.times=[0.5]",
              f"cases.tdc.components.controller.parameters.Mbar_p={m!r}"]
             for m in np.geomspace(0.07, 1.0, n_runs).tolist()]
    run_point(path, tasks[0], "tdc", stability)
    reference = reference_speedup(workers)
    load_before = os.getloadavg()[0]
    serial_times: list[float] = []
    parallel_times: list[float] = []
    task_sums: dict[str, list[float]] = {"serial": [], "parallel": []}
    statuses: set[str] = set()
    t0 = time.perf_counter()
    with dask_client(None, workers) as client:
        client.run(_warm)
        client.run(run_point, path, tasks[0], "tdc", stability)
        startup_s = time.perf_counter() - t0
        for rep in range(repeats):
            t0 = time.perf_counter()
            serial_res = [run_point(path, t, "tdc", stability) for t in tasks]
            serial_times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            futs = [client.submit(run_point, path, t, "tdc", stability, key=f"bench-{rep}-{i}")
                    for i, t in enumerate(tasks)]
            parallel_res = client.gather(futs)  # the client's own, not dask's default client
            parallel_times.append(time.perf_counter() - t0)
            for name, res in (("serial", serial_res), ("parallel", parallel_res)):
                task_sums[name].append(sum(r["wall_time_s"] for r in res))
                statuses.update(r["status"] for r in res)
    if statuses != {"ok"}:
        raise PviCosimError(f"measure_speedup: not every run succeeded ({', '.join(sorted(statuses))})")
    serial_s, parallel_s = min(serial_times), min(parallel_times)
    # Task sums: if the parallel tasks took much longer each than the serial ones, other processes
    # were competing for the cores (reference_speedup and the load average say the same).
    return {"serial_s": serial_s, "parallel_s": parallel_s, "speedup": serial_s / parallel_s, "n_runs": n_runs,
            "workers": workers, "startup_s": startup_s, "startup_included": False, "run_stop_s": stop,
            "repeats": repeats, "serial_runs_s": serial_times, "parallel_runs_s": parallel_times,
            "serial_task_sum_s": task_sums["serial"], "parallel_task_sum_s": task_sums["parallel"],
            "reference_speedup": reference, "load_avg_1min_before": load_before, "cpu_count": os.cpu_count()}
