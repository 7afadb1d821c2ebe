"""End-to-end runs of every shipped scenario (short stop times) and the CLI's error contract."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.io.atomic import read_csv

ROOT = Path(__file__).resolve().parents[2]
SHIPPED_CASES = ("passive", "tdc", "tdc_literal", "pid", "tdc_tuned")


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pvi_cosim", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=600)


@pytest.mark.parametrize("name, stop, hammer_at", [("hammer", "2.5", None), ("seismic", "3", None),
                                                  ("combined", "3", "1.0")])
def test_every_shipped_scenario_runs(tmp_path, name, stop, hammer_at):
    args = ["run", str(ROOT / "scenarios" / f"{name}.yaml"), "--out", str(tmp_path), "--quiet",
            "--set", f"experiment.stop={stop}"]
    if hammer_at:
        args += ["--set", f"disturbances.blow.times=[{hammer_at}]"]
    p = cli(*args)
    assert p.returncode == 0, p.stderr
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["scenario"] == name and set(doc["cases"]) == set(SHIPPED_CASES)
    # The printed gains are a demonstrated instability (cases.tdc_literal.expect: unstable): the valve
    # limit holds a limit cycle, caught by the scenario's saturation check; every row is still written.
    expected = {**dict.fromkeys(SHIPPED_CASES, "ok"), "tdc_literal": "unstable"}
    assert {c: doc["cases"][c]["status"] for c in SHIPPED_CASES} == expected
    for case in SHIPPED_CASES:
        data = read_csv(tmp_path / f"{case}.csv")
        assert data["time"][-1] == pytest.approx(float(stop))
        assert len(data["time"]) == round(float(stop) / 0.001) + 1
        assert np.all(np.isfinite(data["plant.a_p"]))
    assert (tmp_path / "response.png").stat().st_size > 10_000
    if name != "hammer":
        assert (tmp_path / "transmissibility.png").exists()
    if name == "hammer":
        assert "settling_time_2pct_s" in doc["cases"]["passive"]
        assert "tde_error_ratio" in doc["cases"]["tdc"]
        assert "tde_error_ratio" not in doc["cases"]["passive"]
        assert "tde_error_ratio" not in doc["cases"]["pid"]
        # The passive isolator rings for ~3 s (it has not settled within this short record); the
        # tuned PID and both TDC designs settle within 0.1 s (docs/findings.md).
        assert doc["cases"]["passive"]["settling_time_2pct_s"] is None
        for case in ("tdc", "pid", "tdc_tuned"):
            assert doc["cases"][case]["settling_time_2pct_s"] < 0.15
    assert "case" in p.stdout and "passive" in p.stdout


def test_passive_hammer_response_is_the_hammer_physics(tmp_path):
    # With the controller off, the payload's velocity change right after the blow equals the
    # impulse over the mass: 2*A*w/pi / m_p (the springs act only over the 8 ms pulse).
    p = cli("run", str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(tmp_path), "--quiet", "--no-plots",
            "--case", "passive", "--set", "experiment.stop=1.1")
    assert p.returncode == 0, p.stderr
    d = read_csv(tmp_path / "passive.csv")
    i = np.searchsorted(d["time"], 1.008 + 1e-9)
    expected = -200.0 * 2 * 0.008 / np.pi / 87.0
    assert d["plant.v_p"][i] == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("args, pattern", [
    (["run", "scenarios/nope.yaml"], "scenarios/nope.yaml: scenario file not found"),
    (["run", "scenarios/hammer.yaml", "--set", "experiment.step=-1"], "experiment.step"),
    (["run", "scenarios/hammer.yaml", "--set", "connections.0.from=plant.nothing"], "connections.0.from"),
    (["run", "scenarios/hammer.yaml", "--set", "components.plant.fmu=missing.fmu"], "components.plant.fmu"),
])
def test_bad_input_exits_2_with_one_line(args, pattern):
    p = cli(*args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert pattern in lines[0]
    assert "Traceback" not in p.stderr


def test_help_on_every_command():
    for args in (["--help"], ["run", "--help"], ["build", "--help"]):
        p = cli(*args)
        assert p.returncode == 0 and "exit codes" in p.stdout


def test_unstable_run_exits_1_and_keeps_rows(tmp_path):
    # A negative Mbar' (outside 0 < Mbar < 2M): the loop diverges after the blow, the stroke limit
    # stops it, and the rows up to there are kept.
    p = cli("run", "scenarios/hammer.yaml", "--out", str(tmp_path), "--quiet", "--no-plots", "--case", "tdc",
            "--set", "components.controller.parameters.Mbar_p=-0.1", "--set", "experiment.stop=5")
    assert p.returncode == 1, p.stdout + p.stderr
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["cases"]["tdc"]["status"] == "unstable"
    d = read_csv(tmp_path / "tdc.csv")
    assert 1.0 < d["time"][-1] < 5.0
    assert "x_p" in doc["cases"]["tdc"]["message"]
