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

import contextlib
import json
import logging
import math
import os
import signal
import socket
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.analysis.metrics import metrics
from pvi_cosim.app.sweepfile import Point, Sweep
from pvi_cosim.core.errors import BadInput, PviCosimError
from pvi_cosim.io.atomic import atomic_write, check_output_dir, write_text

#: Statuses of a point that a rerun keeps; "error" (a worker died, an unexpected exception) reruns.
FINAL_STATUSES = ("ok", "failed", "unstable")

#: Table columns for metrics, in this order first (others follow sorted).
METRIC_ORDER = (*(m.key for m in metrics()), "tail_saturation", "tail_rms", "limit_cycle")


# -- the task a worker runs ----------------------------------------------------------------------


def run_point(scenario_path: str, overrides: list[str], case: str, stability: dict[str, Any],
              keep_series: bool = False) -> dict[str, Any]:
    """Run one case of a scenario with `--set` overrides; never raises (the outcome is in "status").

    Returns {"status", "reason", "metrics", "wall_time_s", "sim_wall_time_s", "worker"} (plus
    "series": {column: array} with keep_series). Runs in a dask worker or in-process alike.
    """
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
        result, metrics = run_case(scenario, system, sources, sigs, record=scenario.record_variables(case),
                                   case=case)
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


# -- stored results --------------------------------------------------------------------------------


class PointStore:
    """One JSON file per finished point under `folder`, written atomically."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def load(self, keys: set[str]) -> dict[str, dict[str, Any]]:
        out = {}
        for key in keys:
            path = self.path(key)
            if not path.is_file():
                continue
            try:
                doc = json.loads(path.read_text())
            except (OSError, ValueError):
                continue  # unreadable: the point simply runs again
            if isinstance(doc, dict) and doc.get("key") == key:
                out[key] = doc
        return out

    def write(self, doc: dict[str, Any]) -> Path:
        return write_text(self.path(doc["key"]), json.dumps(doc, indent=1, allow_nan=False, default=_plain) + "\n")


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    return value


# -- the sweep -------------------------------------------------------------------------------------


@dataclass
class SweepRun:
    """What `run_sweep` did: `rows` (one per point, as in the table), how many points ran now."""

    sweep: str
    out_dir: Path
    rows: list[dict[str, Any]]
    ran: int
    skipped: int
    interrupted: bool = False
    files: list[Path] = field(default_factory=list)
    wall_time_s: float = 0.0

    def counts(self) -> dict[str, int]:
        return dict(Counter(r["status"] for r in self.rows))


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, *, connect_timeout: float = 30.0,
                dashboard: bool = False) -> Iterator[Any]:
    """A dask Client: on the cluster at `scheduler`, else on a LocalCluster of `workers` processes
    (default: one per core) with one thread each. pythonfmu FMUs embed Python in the host process,
    so every worker process gets its own FMU instances; threads would share one interpreter."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise BadInput("--workers: sizes the local cluster; an existing cluster (--scheduler) has its own")
        client = _connect(Client, scheduler, connect_timeout)
        with client:
            yield client
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise BadInput(f"--workers: must be at least 1, got {n}")
    # Worker processes inherit an ignored SIGINT: Ctrl-C in a terminal reaches the whole process
    # group, and only the client should handle it (stop, keep what finished, close the cluster)
    # instead of every worker dying with a traceback.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        # Loopback only: the scheduler and workers take pickled tasks from anyone who reaches them.
        # dashboard_address=None does not turn the dashboard off (dask/distributed#8136): the
        # scheduler's HTTP server always starts, so it gets a free loopback port and, unless asked
        # for, no dashboard pages (only dask's health endpoint answers there).
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": bool(dashboard)},
                               silence_logs=logging.ERROR)
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    with cluster, Client(cluster) as client:
        yield client


def _connect(client_cls: Any, scheduler: str, timeout: float) -> Any:
    """A Client of the cluster at `scheduler`, or BadInput within about `timeout` seconds: dask's own
    timeout covers the TCP connect but not a peer that accepts and never answers its handshake, so
    the connection is made on a thread that is given up on when the time is over."""
    if not (math.isfinite(timeout) and 0 < timeout <= 3600):
        raise BadInput(f"--connect-timeout: {timeout:g} is not a number of seconds in (0, 3600]")
    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = client_cls(scheduler, timeout=f"{timeout}s", set_as_default=False)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            box["error"] = exc

    # A daemon thread: one stuck in a handshake must not keep the process from exiting.
    worker = threading.Thread(target=connect, name="pvi-connect", daemon=True)
    worker.start()
    worker.join(timeout + 1.0)
    if "client" in box:
        return box["client"]
    exc = box.get("error")
    if exc is None or isinstance(exc, TimeoutError):
        raise BadInput(f"--scheduler {scheduler}: no answer from a dask scheduler within {timeout:g} s "
                       "(--connect-timeout); check the address and that the scheduler is running")
    if isinstance(exc, OSError | ValueError):
        raise BadInput(f"--scheduler {scheduler}: cannot connect ({' '.join(str(exc).split()) or type(exc).__name__})")
    raise exc


def run_sweep(sweep: Sweep, out_dir: Path, *, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, keep_series: bool = False, plots: bool = True,
              client: Any = None, connect_timeout: float = 30.0, dashboard: bool = False) -> SweepRun:
    """Run every point of `sweep` not yet stored in `out_dir`, then write the table and figures.

    `client`: an existing dask Client to use (else one is made by `dask_client`). Writes
    `out_dir/points/<key>.json` per point, `sweep.parquet`, `sweep.csv`, the figures, and with
    keep_series `series/<key>.csv`. Ctrl-C stops submitting, keeps what finished and returns with
    interrupted = True. `connect_timeout` [s] bounds connecting to `scheduler`; `dashboard` starts
    the local cluster's dashboard (on 127.0.0.1; off by default).
    """
    t0 = time.perf_counter()
    if scheduler is not None and workers is not None:
        raise BadInput("--workers: sizes the local cluster; an existing cluster (--scheduler) has its own")
    if workers is not None and workers < 1:
        raise BadInput(f"--workers: must be at least 1, got {workers}")
    points = sweep.points()
    sweep.check_points(points)  # also builds the FMUs here, once, before any worker needs them
    check_output_dir(out_dir, ["sweep.parquet", "sweep.csv"])
    store = PointStore(out_dir / "points")
    series_dir = out_dir / "series"
    done = store.load({p.key for p in points})

    def finished(p: Point) -> bool:
        rec = done.get(p.key)
        if rec is None or rec.get("status") not in FINAL_STATUSES:
            return False
        return not keep_series or (series_dir / f"{p.key}.csv").is_file()

    todo: dict[str, Point] = {}
    for p in points:
        if not finished(p) and p.key not in todo:
            todo[p.key] = p
    skipped = len({p.key for p in points}) - len(todo)
    interrupted, ran = False, 0
    if todo:
        if client is not None:
            interrupted, ran = _run_points(client, sweep, todo, store, done, series_dir, keep_series, progress,
                                           skipped, len(todo) + skipped)
        else:
            n = None if scheduler is not None else min(workers or (os.cpu_count() or 1), len(todo))
            with dask_client(scheduler, n, connect_timeout=connect_timeout, dashboard=dashboard) as c:
                interrupted, ran = _run_points(c, sweep, todo, store, done, series_dir, keep_series, progress,
                                               skipped, len(todo) + skipped)
    rows = [table_row(sweep, p, done.get(p.key)) for p in points]
    run = SweepRun(sweep.name, out_dir, rows, ran=ran, skipped=skipped, interrupted=interrupted)
    run.files += write_table(rows, sweep, out_dir)
    if plots:
        from pvi_cosim.app.sweep_plots import sweep_figures

        run.files += sweep_figures(sweep, rows, out_dir)
    run.wall_time_s = time.perf_counter() - t0
    return run


def _run_points(client: Any, sweep: Sweep, todo: dict[str, Point], store: PointStore,
                done: dict[str, dict[str, Any]], series_dir: Path, keep_series: bool, progress: bool,
                initial: int, total: int) -> tuple[bool, int]:
    """Submit `todo`, store each result as it arrives; (interrupted, number of points stored)."""
    from distributed import as_completed
    from tqdm import tqdm

    stability = sweep.model.stability.model_dump()
    path = str(sweep.scenario_path.resolve())
    futures = {}
    for key, p in todo.items():
        # The dask key is the point's: two clients asking the same cluster for one point share its run.
        fut = client.submit(run_point, path, list(p.overrides), sweep.case, stability, keep_series,
                            key=f"pvi-point-{key}{'-series' if keep_series else ''}")
        futures[fut.key] = (fut, p)
    counts: Counter[str] = Counter()
    bar = tqdm(total=total, initial=initial, unit="run", desc=sweep.name, disable=not progress,
               dynamic_ncols=True, smoothing=0.1)
    try:
        for fut in as_completed([f for f, _ in futures.values()]):
            _, p = futures[fut.key]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the point is recorded as an error
                res = {"status": "error", "reason": f"{type(exc).__name__}: {exc}", "metrics": {},
                       "wall_time_s": None, "sim_wall_time_s": None, "worker": None}
            fut.release()
            series = res.pop("series", None)
            if series is not None:
                _write_series(series_dir / f"{p.key}.csv", series)
            doc = {"key": p.key, "sweep": sweep.name, "index": p.index, "values": p.values,
                   "overrides": list(p.overrides), **_finite(res),
                   "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
            store.write(doc)
            done[p.key] = doc
            counts[doc["status"]] += 1
            bar.update(1)
            bar.set_postfix_str(" ".join(f"{k}={v}" for k, v in sorted(counts.items())), refresh=False)
    except KeyboardInterrupt:
        client.cancel([f for f, _ in futures.values()])
        return True, sum(counts.values())
    finally:
        bar.close()
    return False, sum(counts.values())


def _write_series(path: Path, series: dict[str, np.ndarray]) -> None:
    from pvi_cosim.core.results import RunResult
    from pvi_cosim.io.atomic import write_csv

    path.parent.mkdir(parents=True, exist_ok=True)
    cols = {k: np.asarray(v, dtype=float) for k, v in series.items() if k != "time"}
    write_csv(path, RunResult(time=np.asarray(series["time"], dtype=float), columns=cols))


# -- the table -------------------------------------------------------------------------------------


def table_row(sweep: Sweep, p: Point, rec: dict[str, Any] | None) -> dict[str, Any]:
    """One table row: index, key, the point's values, its metrics, status, reason, wall time."""
    row: dict[str, Any] = {"index": p.index, "key": p.key}
    row.update(p.values)
    if rec is None:
        row.update(status="pending", reason=None, wall_time_s=None, sim_wall_time_s=None)
        return row
    for name, value in (rec.get("metrics") or {}).items():
        row[name] = value
    row.update(status=rec.get("status"), reason=rec.get("reason"), wall_time_s=rec.get("wall_time_s"),
               sim_wall_time_s=rec.get("sim_wall_time_s"))
    return row


def table_columns(rows: list[dict[str, Any]], sweep: Sweep) -> list[str]:
    head = ["index", "key", *sweep.keys]
    tail = ["status", "reason", "wall_time_s", "sim_wall_time_s"]
    seen = {k for r in rows for k in r} - set(head) - set(tail)
    metrics = [m for m in METRIC_ORDER if m in seen] + sorted(seen - set(METRIC_ORDER))
    return head + metrics + tail


def _arrow_column(values: list[Any]) -> Any:
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if not present:
        return pa.array(values, type=pa.float64())
    if all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def write_table(rows: list[dict[str, Any]], sweep: Sweep, out_dir: Path) -> list[Path]:
    """`sweep.parquet` and `sweep.csv` in `out_dir`, written atomically; returns their paths."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    names = table_columns(rows, sweep)
    table = pa.table({n: _arrow_column([r.get(n) for r in rows]) for n in names})
    out = []
    for name, write in (("sweep.parquet", pq.write_table), ("sweep.csv", pacsv.write_csv)):
        out.append(atomic_write(out_dir / name, lambda fh, write=write: write(table, fh), binary=True))
    return out


def read_table(path: Path) -> list[dict[str, Any]]:
    """The rows of a `sweep.parquet` written by `write_table`."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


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
    from distributed import wait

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
            wait(futs)
            parallel_times.append(time.perf_counter() - t0)
            parallel_res = [f.result() for f in futs]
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
