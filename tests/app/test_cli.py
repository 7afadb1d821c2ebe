"""End-to-end runs of every shipped scenario (short stop times) and the CLI's error contract."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.io.atomic import read_csv

ROOT = Path(__file__).resolve().parents[2]
SHIPPED_CASES = ("passive", "tdc", "tdc_literal", "pid", "tdc_tuned")


sys.path[:0] = [str(ROOT / "fmus" / d) for d in ("pvi_plant", "tdc_controller", "pid_controller")]
import pvi_plant_model  # noqa: E402
from pid_law import PidLaw, PidParams  # noqa: E402
from tdc_law import TdcLaw, TdcParams  # noqa: E402


def _law(case: str) -> TdcLaw | PidLaw:
    """hammer.yaml's control law of `case`, with the gains read from the YAML file (data, not code)."""
    doc = yaml.safe_load((ROOT / "scenarios" / "hammer.yaml").read_text())
    ctl = doc["cases"][case]["components"]["controller"]
    params = {**(doc["components"]["controller"]["parameters"] if "fmu" not in ctl else {}), **ctl["parameters"]}
    params.pop("enabled", None)
    return PidLaw(PidParams(**params)) if ctl.get("fmu") == "PidController" else TdcLaw(TdcParams(**params))


def _plain_loop(case: str, stop: float = 2.5, h: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """a_p of hammer.yaml's `case` on the idealised rig as a plain loop: the law samples the sensor at
    t_k, the plant model steps over [t_k, t_k + h] holding the command and the blow's mean force."""
    plant, law = pvi_plant_model.PlantModel(), _law(case)
    t = np.arange(round(stop / h) + 1) * h
    lo, hi = np.clip(t - 1.0, 0.0, 0.008), np.clip(t + h - 1.0, 0.0, 0.008)
    force = -200.0 * 0.008 / np.pi * (np.cos(np.pi * lo / 0.008) - np.cos(np.pi * hi / 0.008)) / h
    a = [plant.a_p]
    for k in range(len(t) - 1):
        plant.step(t[k], h, (law.sample(plant.acc_sensor, h), 0.0, 0.0, 0.0, float(force[k])))
        a.append(plant.a_p)
    return t, np.array(a)


def _settling(t: np.ndarray, a: np.ndarray, blow: float = 1.0) -> float:
    """The 2 % settling time after the blow, interpolated (the paper's footnote 4), written out here."""
    after = t >= blow
    e, ta = np.abs(a[after]), t[after]
    band = 0.02 * e.max()
    k = int(np.flatnonzero(e > band)[-1])
    return float(ta[k] + (e[k] - band) / (e[k] - e[k + 1]) * (ta[k + 1] - ta[k]) - blow)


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
        # tuned PID and both TDC designs settle within 0.1 s on the realistic rig (docs/findings.md):
        # the reference run's values to the record's 1 ms (regression guard; the independent check
        # is test_settling_times_are_the_plain_loops_on_the_idealised_rig).
        assert doc["cases"]["passive"]["settling_time_2pct_s"] is None
        for case, golden in (("tdc", 0.0988), ("pid", 0.0580), ("tdc_tuned", 0.0975)):
            assert doc["cases"][case]["settling_time_2pct_s"] == pytest.approx(golden, abs=1e-3), case
    assert "case" in p.stdout and "passive" in p.stdout


def test_passive_hammer_response_is_the_hammer_physics(tmp_path, passive_hammer):
    # With the controller off, the payload's velocity change right after the blow equals the
    # impulse over the mass: 2*A*w/pi / m_p (the springs act only over the 8 ms pulse).
    p = cli("run", str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(tmp_path), "--quiet", "--no-plots",
            "--case", "passive", "--set", "experiment.stop=1.1")
    assert p.returncode == 0, p.stderr
    d = read_csv(tmp_path / "passive.csv")
    i = np.searchsorted(d["time"], 1.008 + 1e-9)
    expected = -200.0 * 2 * 0.008 / np.pi / 87.0
    # The springs act over the 8 ms pulse: measured 1.10 % below the impulse over the mass.
    assert d["plant.v_p"][i] == pytest.approx(expected, rel=0.015)
    # ... and exactly the linear passive isolator's response (tests/conftest.py).
    passive_hammer(d["time"], d["plant.x_p"], d["plant.v_p"])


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


def test_passive_transmissibility_metrics_are_the_analytic_ones(tmp_path, capsys, passive_isolator):
    # metrics.json of a short seismic run (0.5 Hz bins, 20 segments) against the linear passive
    # isolator's T = (k + i c w) / (k - m w^2 + i c w), payload over base (1/T would read 20x too high).
    from pvi_cosim.app.cli import main

    M_P, K_PASSIVE, C_PASSIVE = passive_isolator

    assert main(["run", str(ROOT / "scenarios" / "seismic.yaml"), "--out", str(tmp_path), "--quiet", "--no-plots",
                 "--case", "passive", "--set", "experiment.stop=41", "--set", "analysis.transient=1",
                 "--set", "analysis.resolution=0.5", "--set", "analysis.averages=null"]) == 0
    capsys.readouterr()
    m = json.loads((tmp_path / "metrics.json").read_text())["cases"]["passive"]
    f = np.arange(0.0, 500.25, 0.5)
    w = 2 * np.pi * f
    T = np.abs((K_PASSIVE + 1j * C_PASSIVE * w) / (K_PASSIVE - M_P * w**2 + 1j * C_PASSIVE * w))
    band = (f >= 10.0) & (f <= 30.0)
    # Away from the resonance the H1 estimate of this noiseless linear system is off only by the
    # Hann window's leakage: measured 5.2e-4.
    assert m["transmissibility_rms_10_30hz"] == pytest.approx(np.sqrt(np.mean(T[band] ** 2)), rel=2e-3)
    # The 0.16 Hz wide resonance is smeared by 0.5 Hz bins (measured 0.77 of the analytic peak), but
    # it is read in the right bin, 3.5 Hz (f_n = 3.26 Hz).
    assert m["transmissibility_peak_freq"] == pytest.approx(f[f >= 0.4][np.argmax(T[f >= 0.4])], abs=1e-9) == 3.5
    assert 0.6 < m["transmissibility_peak"] / T[f >= 0.4].max() < 0.9


def test_settling_times_are_the_plain_loops_on_the_idealised_rig(tmp_path, capsys):
    # The co-simulation (master, FMUs, runner, metrics) on the idealised rig (no sensor noise, no
    # levelling: pvi_cosim.design.rig.idealised_overrides) against a plain loop of the plant model and
    # the laws and a settling time computed here. Measured: a_p to 2.0e-15 m/s2, settling to 2.2e-16 s
    # (TDC 0.0973 s, PID 0.0579 s, tuned TDC 0.0947 s).
    from pvi_cosim.app.cli import main
    from pvi_cosim.design.rig import idealised_overrides
    from pvi_cosim.io.atomic import read_csv as read

    sets = [x for o in idealised_overrides("hammer") for x in ("--set", o)]
    assert main(["run", str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(tmp_path), "--quiet", "--no-plots",
                 "--case", "tdc", "--case", "pid", "--case", "tdc_tuned", "--set", "experiment.stop=2.5", *sets]) == 0
    capsys.readouterr()
    doc = json.loads((tmp_path / "metrics.json").read_text())
    for case in ("tdc", "pid", "tdc_tuned"):
        t, a = _plain_loop(case)
        cosim = read(tmp_path / f"{case}.csv")["plant.a_p"]
        assert np.max(np.abs(cosim - a)) <= 1e-12 * np.max(np.abs(a)), case
        assert doc["cases"][case]["settling_time_2pct_s"] == pytest.approx(_settling(t, a), rel=1e-9), case
