"""Sweep files (validation, deterministic points) and sweeps on a dask LocalCluster (resume, failures)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyarrow.csv as pacsv
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from pvi_cosim.app.sweep import dask_client, measure_speedup, read_table, run_sweep
from pvi_cosim.app.sweepfile import Sweep, yaml_value
from pvi_cosim.core.errors import BadInput

ROOT = Path(__file__).resolve().parents[2]
HAMMER = ROOT / "scenarios" / "hammer.yaml"
SHORT = {"experiment.stop": 0.4, "disturbances.blow.times": [0.05]}  # the tail metrics need the blow over


def write_sweep(tmp_path: Path, doc: dict, name: str = "sweep.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def base_doc(**extra: object) -> dict:
    return {"name": "t", "scenario": str(HAMMER), "case": "tdc", "set": dict(SHORT), **extra}


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


# -- sweep files -----------------------------------------------------------------------------------


@pytest.mark.parametrize("extra, expected", [
    ({"grdi": {}}, "grdi: unknown key"),
    ({"grid": {"controller.Mbar_p": {"linspace": [0.1, 1.0, 3], "values": [1.0]}}},
     "grid.controller.Mbar_p: give exactly one of"),
    ({"grid": {"controller.Mbar_p": {"logspace": {"start": 0.0, "stop": 1.0, "num": 3}}}},
     "grid.controller.Mbar_p: logspace start and stop must be > 0"),
    ({"grid": {"controller.Mbar_p": {"linspace": [0.1, 1.0]}}}, "grid.controller.Mbar_p.linspace"),
    ({"monte_carlo": {"draws": 3, "vary": {"plant.m_p": {"uniform": [60, 120]}}}}, "monte_carlo.seed: required"),
    ({"monte_carlo": {"seed": 1, "draws": 3, "vary": {"plant.m_p": {"uniform": [120, 60]}}}},
     "monte_carlo.vary.plant.m_p: uniform: low 120.0 must be below high 60.0"),
    ({"monte_carlo": {"seed": 1, "draws": 3, "vary": {"plant.m_p": {"normal": [80, 5], "uniform": [1, 2]}}}},
     "monte_carlo.vary.plant.m_p: give exactly one of"),
    ({"grid": {"experiment.stop": [0.1]}}, "grid: experiment.stop is also in set"),
    ({"grid": {"controler.Mbar_p": [0.1]}}, "grid: controler.Mbar_p: neither component.parameter"),
    ({"case": "nope"}, "case: "),
    ({"scenario": "missing.yaml"}, "scenario: base scenario"),
    ({"plots": {"map": {"x": "controller.Mbar_p", "y": "controller.f_n"}}}, "plots.map: controller.Mbar_p is not"),
    ({"set": {"experiment.stop": "soon"}}, "set: "),
])
def test_bad_sweep_files_name_file_and_key(tmp_path, extra, expected):
    doc = base_doc()
    doc.update(extra)
    path = write_sweep(tmp_path, doc)
    with pytest.raises(BadInput) as err:
        Sweep.load(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: ") and expected in msg and "\n" not in msg


def test_points_are_checked_against_the_fmus_before_running(tmp_path):
    path = write_sweep(tmp_path, base_doc(grid={"controller.Mbar": [0.1, 0.2]}))
    sweep = Sweep.load(path)
    with pytest.raises(BadInput, match=r"sweep\.yaml: grid\.controller\.Mbar: .*Mbar"):
        sweep.check_points(sweep.points())
    path = write_sweep(tmp_path, base_doc(grid={"plant.noise_seed": [1, 2.5]}))
    sweep = Sweep.load(path)
    with pytest.raises(BadInput, match=r"point 1 \(plant.noise_seed=2.5\): .*noise_seed"):
        sweep.check_points(sweep.points())
    # relative draws need a numeric base value
    path = write_sweep(tmp_path, base_doc(monte_carlo={"seed": 1, "draws": 2, "vary": {"controller.enabled":
                                                                                      {"relative": 10}}}))
    with pytest.raises(BadInput, match=r"monte_carlo\.vary\.controller\.enabled\.relative: the base value is True"):
        Sweep.load(path).points()


def test_grid_is_a_full_product_and_component_keys_win_over_the_case(tmp_path):
    doc = base_doc(grid={"controller.Mbar_p": {"logspace": {"start": 0.01, "stop": 1.0, "num": 3}},
                         "controller.f_n": {"linspace": [10, 30, 2]},
                         "controller.enabled": [False]})
    sweep = Sweep.load(write_sweep(tmp_path, doc))
    points = sweep.points()
    assert [p.values["controller.Mbar_p"] for p in points] == pytest.approx([0.01, 0.01, 0.1, 0.1, 1.0, 1.0])
    assert [p.values["controller.f_n"] for p in points] == [10.0, 30.0] * 3
    assert len({p.key for p in points}) == 6
    systems = sweep.check_points(points)
    ctl = systems[3].component("controller").parameters
    # hammer.yaml's tdc case sets enabled: true; the sweep's value is applied on top of the case
    assert ctl["enabled"] is False and ctl["Mbar_p"] == pytest.approx(0.1) and ctl["f_n"] == 30.0
    assert "cases.tdc.components.controller.parameters.f_n=30.0" in points[3].overrides


def test_monte_carlo_points_are_deterministic(tmp_path):
    mc = {"seed": 7, "draws": 20, "vary": {
        "plant.m_p": {"uniform": [60.0, 120.0]},
        "plant.valve_tau": {"relative": 50},
        "plant.valve_K": {"relative": {"percent": 10, "nominal": 2e-4, "distribution": "normal"}},
        "plant.sensor_noise_rms": {"normal": {"mean": 0.001, "std": 0.002, "low": 0.0}},
        "plant.noise_seed": {"integers": [0, 9]},
        "experiment.stop": {"loguniform": [0.1, 0.3]}}}
    doc = base_doc(monte_carlo=mc)
    doc["set"] = {"disturbances.blow.times": [0.05]}
    a = Sweep.load(write_sweep(tmp_path, doc)).points()
    b = Sweep.load(write_sweep(tmp_path, doc, "copy.yaml")).points()
    assert [p.values for p in a] == [p.values for p in b] and [p.key for p in a] == [p.key for p in b]
    m = [p.values["plant.m_p"] for p in a]
    tau = [p.values["plant.valve_tau"] for p in a]  # base: the FMU's start value, 5 ms
    assert all(60 <= x <= 120 for x in m) and all(0.0025 <= x <= 0.0075 for x in tau)
    assert max(tau) - min(tau) > 0.002
    assert all(p.values["plant.sensor_noise_rms"] >= 0 for p in a)
    assert all(isinstance(p.values["plant.noise_seed"], int) for p in a)
    assert all(0.1 <= p.values["experiment.stop"] <= 0.3 for p in a)
    doc["monte_carlo"]["seed"] = 8
    c = Sweep.load(write_sweep(tmp_path, doc)).points()
    assert [p.values for p in c] != [p.values for p in a]


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_override_values_read_back_exactly(x):
    assert yaml.safe_load(yaml_value(x)) == x


def test_shipped_sweeps_load():
    grid = Sweep.load(ROOT / "scenarios" / "sweep_mbar_fn.yaml")
    assert len(grid.points()) == 14 * 8 and grid.case == "tdc"
    big = Sweep.load(ROOT / "scenarios" / "sweep_monte_carlo.yaml")
    assert big.model.monte_carlo is not None and big.model.monte_carlo.draws == 10_000
    mc = Sweep.load(ROOT / "scenarios" / "sweep_robustness.yaml")
    points = mc.points()
    assert len(points) == 50 and len({p.key for p in points}) == 50
    assert {"plant.m_p", "plant.valve_tau", "plant.valve_K", "plant.sensor_noise_rms"} <= set(points[0].values)


# -- sweeps on a LocalCluster ----------------------------------------------------------------------


def test_small_sweep_resumes_and_draws_the_map(tmp_path, client):
    doc = base_doc(grid={"controller.Mbar_p": [0.1, 3.0], "controller.f_n": [10.0, 22.0]})
    sweep = Sweep.load(write_sweep(tmp_path, doc))
    out = tmp_path / "out"
    run = run_sweep(sweep, out, client=client, progress=False)
    assert (run.ran, run.skipped, run.interrupted) == (4, 0, False)
    rows = read_table(out / "sweep.parquet")
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert all(r["status"] == "ok" and r["reason"] is None for r in rows)
    for r in rows:
        assert r["wall_time_s"] > 0 and r["tde_error_ratio"] is not None
        assert {"settling_time_2pct_s", "peak_response", "tail_saturation", "limit_cycle"} <= set(r)
    # beyond the sampled loop's upper limit (1.29 V/(m/s3)) the valve chatters at its limit
    by = {(r["controller.Mbar_p"], r["controller.f_n"]): r for r in rows}
    assert by[(3.0, 22.0)]["limit_cycle"] is True and by[(0.1, 22.0)]["limit_cycle"] is False
    csv = pacsv.read_csv(out / "sweep.csv").to_pylist()
    assert [r["key"] for r in csv] == [r["key"] for r in rows]
    assert csv[0]["tde_error_ratio"] == pytest.approx(rows[0]["tde_error_ratio"], rel=1e-12)
    assert (out / "map.png").stat().st_size > 20_000
    stored = sorted((out / "points").glob("*.json"))
    assert len(stored) == 4 and not list(out.glob("series"))
    stamps = {p.name: json.loads(p.read_text())["finished"] for p in stored}

    again = run_sweep(sweep, out, client=client, progress=False, plots=False)
    assert (again.ran, again.skipped) == (0, 4)
    assert {p.name: json.loads(p.read_text())["finished"] for p in stored} == stamps
    assert read_table(out / "sweep.parquet") == rows

    # an interrupted sweep: one point lost its result, so only that one runs again
    (out / "points" / f"{rows[2]['key']}.json").unlink()
    third = run_sweep(sweep, out, client=client, progress=False, plots=False)
    assert (third.ran, third.skipped) == (1, 3)
    assert read_table(out / "sweep.parquet")[2]["tde_error_ratio"] == pytest.approx(rows[2]["tde_error_ratio"])


def test_failed_and_unstable_points_are_recorded_with_their_reason(tmp_path, client):
    # m_p = -1 is refused by the plant FMU at initialization; x_p0 = 5 cm starts outside limits.plant.x_p
    doc = base_doc(grid={"plant.m_p": [87.0, -1.0], "plant.x_p0": [0.0, 0.05]})
    doc["set"]["fmu_logging.plant"] = True  # the plant says why in its log, which is off by default
    out = tmp_path / "out"
    run = run_sweep(Sweep.load(write_sweep(tmp_path, doc)), out, client=client, progress=False)
    rows = {(r["plant.m_p"], r["plant.x_p0"]): r for r in read_table(out / "sweep.parquet")}
    assert rows[(87.0, 0.0)]["status"] == "ok"
    assert rows[(87.0, 0.05)]["status"] == "unstable"
    assert "plant.x_p" in rows[(87.0, 0.05)]["reason"] and "out of range" in rows[(87.0, 0.05)]["reason"]
    for x0 in (0.0, 0.05):
        r = rows[(-1.0, x0)]
        assert r["status"] == "failed" and "m_p=-1.0 must be > 0" in r["reason"]
        assert r["settling_time_2pct_s"] is None
    assert run.counts() == {"ok": 1, "unstable": 1, "failed": 2}
    # failed and unstable are final: a rerun does not repeat them
    assert run_sweep(Sweep.load(tmp_path / "sweep.yaml"), out, client=client, progress=False, plots=False).ran == 0


def test_monte_carlo_sweep_histograms_and_kept_series(tmp_path, client):
    doc = base_doc(monte_carlo={"seed": 3, "draws": 3, "vary": {"plant.m_p": {"uniform": [60.0, 120.0]},
                                                                "plant.valve_K": {"relative": 50}}})
    out = tmp_path / "out"
    sweep = Sweep.load(write_sweep(tmp_path, doc))
    run = run_sweep(sweep, out, client=client, progress=False)
    assert run.ran == 3 and (out / "robustness.png").stat().st_size > 20_000
    assert not (out / "series").exists()
    # asking for the time series reruns the points that have none
    run = run_sweep(sweep, out, client=client, progress=False, keep_series=True, plots=False)
    assert run.ran == 3
    series = sorted((out / "series").glob("*.csv"))
    assert len(series) == 3
    header = series[0].read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "plant.a_p" in header
    assert len(series[0].read_text().splitlines()) == 1 + 401


def test_cli_sweep(tmp_path):
    path = write_sweep(tmp_path, base_doc(grid={"controller.Mbar_p": [0.1, 0.2]}))
    cmd = [sys.executable, "-m", "pvi_cosim", "sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "1",
           "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "2 points (2 run now, 0 already done): ok 2" in p.stdout
    assert (tmp_path / "o" / "sweep.parquet").is_file()
    bad = write_sweep(tmp_path, base_doc(grid={"controller.Mbar_p": {"linspace": [1, 2]}}), "bad.yaml")
    p = subprocess.run([*cmd[:4], str(bad)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "bad.yaml: grid.controller.Mbar_p" in p.stderr
    p = subprocess.run([*cmd, "--scheduler", "tcp://127.0.0.1:1"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "--workers" in p.stderr


def test_measure_speedup_reports_both_timings():
    # Only the shape and the consistency of the report: speed is not measured in tests.
    r = measure_speedup(n_runs=2, workers=1, stop=0.2)
    assert set(r) >= {"serial_s", "parallel_s", "speedup", "n_runs", "workers", "startup_s"}
    assert r["n_runs"] == 2 and r["workers"] == 1 and r["serial_s"] > 0 and r["parallel_s"] > 0
    assert r["speedup"] == pytest.approx(r["serial_s"] / r["parallel_s"])
