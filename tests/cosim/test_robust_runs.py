"""Faulty FMUs, the step watchdog, divergence, Ctrl-C and reproducibility, end to end.

The faulty FMU (tests/fmus/Faulty.py) behaves until t reaches `fault_at`, then returns a failed
step, raises, outputs NaN or never returns, depending on `mode`.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim.master import simulate
from pvi_cosim.io.atomic import read_csv

ROOT = Path(__file__).resolve().parents[2]


def faulty_scenario(tmp_path: Path, fmus: dict[str, Path], mode: int, fault_at: float = 0.02,
                    **experiment: float) -> Path:
    doc = {
        "name": "faulty",
        "components": {"bad": {"fmu": str(fmus["Faulty"]), "parameters": {"mode": mode, "fault_at": fault_at}},
                       "plant": {"fmu": str(fmus["Accumulator"]), "parameters": {"x0": 1.0}}},
        "connections": [{"from": "plant.x", "to": "bad.u"}],
        "experiment": {"stop": 0.05, "step": 0.01, "order": ["bad", "plant"], **experiment},
        "record": {"variables": ["bad.y", "plant.x"]},
        "fmu_logging": {"bad": "on"},  # the messages checked below are the FMU's own log
    }
    path = tmp_path / "faulty.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def metrics(out: Path) -> dict:
    return json.loads((out / "metrics.json").read_text())


# -- faulty FMUs -----------------------------------------------------------------------------


@pytest.mark.parametrize("mode, status, what", [
    (1, "failed", "returned discard"),  # pythonfmu reports do_step() -> False as fmi2Discard
    (2, "failed", "returned fatal"),  # ... and an exception inside do_step as fmi2Fatal
    (3, "unstable", "non-finite"),
])
def test_faulty_fmu_stops_with_component_time_log_and_partial_results(tmp_path, test_fmus, capsys, mode, status,
                                                                      what):
    out = tmp_path / "out"
    rc = main(["run", str(faulty_scenario(tmp_path, test_fmus, mode)), "--out", str(out), "--quiet", "--no-plots"])
    assert rc == 1
    case = metrics(out)["cases"]["default"]
    assert case["status"] == status and case["partial"] is True and case["component"] == "bad"
    msg = case["message"]
    assert msg.startswith("bad: ") or msg.startswith("unstable run: bad.y"), msg
    assert what in msg
    data = read_csv(out / "default.csv")
    if mode == 3:  # the NaN comes out of the step that starts at 0.02; its row is kept to show it
        assert case["stopped_at"] == pytest.approx(0.03)
        np.testing.assert_allclose(data["time"], [0, 0.01, 0.02, 0.03])
        assert np.isnan(data["bad.y"][-1])
    else:
        assert case["stopped_at"] == pytest.approx(0.02)
        assert "0.02" in msg and "fault mode" in msg  # the time and the FMU's own log message
        np.testing.assert_allclose(data["time"], [0, 0.01, 0.02])
        np.testing.assert_allclose(data["bad.y"], [0, 1.01, 1.02])
    assert case["rows"] == len(data["time"])
    assert capsys.readouterr().out.count("bad") >= 1


def test_fmu_log_goes_to_the_instance_that_logged_it(test_fmus):
    # fmpy's native logger proxy keeps one global target; every instance must still get its own log.
    s = System([Component("bad", test_fmus["Faulty"], {"mode": 1, "fault_at": 0.01}),
                Component("plant", test_fmus["Accumulator"], {})],
               [Connection(VarRef("plant", "x"), VarRef("bad", "u"))], {}, order=["bad", "plant"])
    r = simulate(s, stop=0.05, step=0.01, logging_on=True)
    assert r.status == "failed"
    assert any("fault mode 1" in m for m in r.log["bad"]), r.log
    assert not any("fault mode" in m for m in r.log["plant"]), r.log


def run_process(args: list[str], env: dict | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pvi_cosim", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout, env=env)


@pytest.mark.parametrize("mode, how", [(4, "option"), (5, "scenario")])
def test_hanging_fmu_is_stopped_by_the_step_watchdog(tmp_path, test_fmus, mode, how):
    # mode 4 sleeps forever inside do_step, mode 5 spins in Python: either way the call never returns.
    extra = {"step_timeout": 1.0} if how == "scenario" else {}
    scenario = faulty_scenario(tmp_path, test_fmus, mode, **extra)
    out = tmp_path / "out"
    args = ["run", str(scenario), "--out", str(out), "--quiet", "--no-plots"]
    if how == "option":
        args += ["--step-timeout", "1"]
    private_tmp = tmp_path / "tmp"
    private_tmp.mkdir()
    t0 = time.monotonic()
    p = run_process(args, timeout=60, env={**os.environ, "TMPDIR": str(private_tmp)})
    assert time.monotonic() - t0 < 45
    assert p.returncode == 1, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "bad: fmi2DoStep(0.02, 0.01) did not return within the step timeout of 1 s" in lines[0]
    case = metrics(out)["cases"]["default"]
    assert case["status"] == "failed" and case["partial"] is True and case["stopped_at"] == pytest.approx(0.02)
    data = read_csv(out / "default.csv")
    np.testing.assert_allclose(data["time"], [0, 0.01, 0.02])
    assert not list(out.glob(".*.partial"))
    assert not list(private_tmp.iterdir()), "extracted FMU folders left behind by the watchdog's exit"


def test_hang_during_initialization_is_stopped_too(tmp_path, test_fmus):
    out = tmp_path / "out"
    p = run_process(["run", str(faulty_scenario(tmp_path, test_fmus, 6)), "--out", str(out), "--quiet",
                     "--no-plots", "--step-timeout", "1"], timeout=60)
    assert p.returncode == 1, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad: initialization did not return within the step timeout of 1 s at t = 0" \
        in lines[0], p.stderr
    case = metrics(out)["cases"]["default"]
    assert case["status"] == "failed" and case["partial"] is True and case["rows"] == 0
    # no signal drives an input here, so there are no signal columns
    assert (out / "default.csv").read_text().splitlines() == ["time,bad.y,plant.x"]


def test_step_timeout_does_not_fire_on_a_healthy_run(tmp_path, test_fmus, capsys):
    out = tmp_path / "out"
    rc = main(["run", str(faulty_scenario(tmp_path, test_fmus, 0)), "--out", str(out), "--quiet", "--no-plots",
               "--step-timeout", "30"])
    assert rc == 0
    assert metrics(out)["cases"]["default"] == {"status": "ok", "partial": False, "rows": 6, "last_time": 0.05}


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_bad_step_timeout_option(tmp_path, test_fmus, capsys, value):
    rc = main(["run", str(faulty_scenario(tmp_path, test_fmus, 0)), "--quiet", "--step-timeout", value])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--step-timeout" in err[0]


def test_second_ctrl_c_ends_a_hanging_run_as_interrupted(tmp_path, test_fmus):
    # Without a watchdog the first Ctrl-C waits for the step to end; the second one breaks the hang.
    out = tmp_path / "out"
    private_tmp = tmp_path / "tmp"
    private_tmp.mkdir()
    p = subprocess.Popen([sys.executable, "-m", "pvi_cosim", "run", str(faulty_scenario(tmp_path, test_fmus, 4)),
                          "--out", str(out), "--quiet", "--no-plots"], cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "TMPDIR": str(private_tmp)})
    try:
        _wait_for(lambda: _fmu_dirs(private_tmp) or time.sleep(0.1), 30)
        time.sleep(1.5)
        p.send_signal(signal.SIGINT)
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        p.kill()
    assert p.returncode == 130, err
    case = metrics(out)["cases"]["default"]
    assert case["status"] == "interrupted" and case["partial"] is True
    assert len(read_csv(out / "default.csv")["time"]) == 3


# -- divergence ------------------------------------------------------------------------------


def test_unstable_tdc_loop_is_reported_as_unstable_with_its_time(tmp_path, capsys):
    # Mbar' = 2.0 is beyond the sampled loop's upper bound (1.29 V/(m/s3) at 1 ms, docs/stability.md).
    # With the shipped +-10 V valve limits the loop only chatters at the limits (bounded); without
    # them it grows until the chamber pressure leaves [0, 2 MPa].
    out = tmp_path / "out"
    rc = main(["run", str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(out), "--quiet", "--no-plots",
               "--case", "tdc", "--set", "experiment.stop=3",
               "--set", "components.controller.parameters.Mbar_p=2.0",
               "--set", "components.controller.parameters.v_limit=1e6",
               "--set", "components.plant.parameters.valve_limit=1e6"])
    assert rc == 1
    case = metrics(out)["cases"]["tdc"]
    assert case["status"] == "unstable" and case["partial"] is True
    assert "plant.P_chamber" in case["message"] and "out of range" in case["message"]
    # The realistic rig's sensor noise starts the growth at once (stopped at 0.09 s); on the noise-free
    # rig it waited for the blow at 1 s.
    assert 0.0 < case["stopped_at"] < 2.0
    data = read_csv(out / "tdc.csv")
    assert data["time"][-1] == pytest.approx(case["stopped_at"])
    assert np.all(np.isfinite(data["plant.x_p"]))
    assert "unstable" in capsys.readouterr().out


# -- Ctrl-C ----------------------------------------------------------------------------------


def _fmu_dirs(tmp: Path) -> list[Path]:
    return list(tmp.glob("pvi-*"))


def _wait_for(cond, timeout: float) -> None:  # noqa: ANN001
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return
    raise AssertionError("timed out waiting")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_during_a_long_run_writes_what_was_computed_and_exits_130(tmp_path, sig):
    # The full 260 s seismic scenario (minutes of work): interrupt it once the FMUs are running.
    # SIGTERM (kill, timeout, a scheduler) is handled like Ctrl-C.
    private_tmp = tmp_path / "tmp"
    private_tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(private_tmp)}
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "pvi_cosim", "run", "scenarios/seismic.yaml", "--out", str(out),
                          "--quiet", "--no-plots"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(lambda: _fmu_dirs(private_tmp) or time.sleep(0.05), 60)
        time.sleep(1.0)
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 130, stdout + stderr
    assert "Traceback" not in stderr
    doc = metrics(out)
    assert list(doc["cases"]) == ["passive"]  # the next case is not started
    case = doc["cases"]["passive"]
    assert case["status"] == "interrupted" and case["partial"] is True
    data = read_csv(out / "passive.csv")
    assert len(data["time"]) == case["rows"] > 10
    assert data["time"][-1] == pytest.approx(case["last_time"]) and case["last_time"] < 260
    assert np.all(np.isfinite(data["plant.a_p"]))
    assert not (out / "tdc.csv").exists()
    assert not list(out.glob(".*.partial"))  # no temporary file left behind
    assert ("interrupted at t =" if sig == signal.SIGINT else "interrupted by SIGTERM at t =") in stdout
    assert stderr.strip().splitlines()[-1].startswith("pvi-cosim: interrupted: scenarios/seismic.yaml: case passive")
    assert not list(private_tmp.glob("pvi-*")), "extracted FMU folders left behind"


# -- reproducibility -------------------------------------------------------------------------


def _seismic(out: Path, *overrides: str) -> bytes:
    rc = main(["run", str(ROOT / "scenarios" / "seismic.yaml"), "--out", str(out), "--quiet", "--no-plots",
               "--case", "tdc", "--set", "experiment.stop=1.5",
               "--set", "components.plant.parameters.sensor_noise_rms=0.002", *overrides])
    assert rc == 0
    return (out / "tdc.csv").read_bytes()


def test_same_seeds_give_byte_identical_csvs_and_other_seeds_differ(tmp_path, capsys):
    first = _seismic(tmp_path / "a")
    assert _seismic(tmp_path / "b") == first
    # Each noise source has its own seed in the scenario: the ground motion and the accelerometer.
    ground = _seismic(tmp_path / "c", "--set", "disturbances.ground.seed=2")
    sensor = _seismic(tmp_path / "d", "--set", "components.plant.parameters.noise_seed=2")
    assert ground != first and sensor != first and ground != sensor
    a, c, d = (read_csv(tmp_path / x / "tdc.csv") for x in "acd")
    assert not np.array_equal(a["base_acceleration"], c["base_acceleration"])
    np.testing.assert_array_equal(a["base_acceleration"], d["base_acceleration"])  # only the sensor noise moved
    assert not np.array_equal(a["plant.acc_sensor"], d["plant.acc_sensor"])
    # Another process with another string-hash seed gives the same bytes (no set or hash order leaks in).
    p = run_process(["run", "scenarios/seismic.yaml", "--out", str(tmp_path / "e"), "--quiet", "--no-plots",
                     "--case", "tdc", "--set", "experiment.stop=1.5",
                     "--set", "components.plant.parameters.sensor_noise_rms=0.002"],
                    env={**os.environ, "PYTHONHASHSEED": "12345"})
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "e" / "tdc.csv").read_bytes() == first


# -- atomic writes ---------------------------------------------------------------------------


def test_interrupted_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    from pvi_cosim.core.results import RunResult
    from pvi_cosim.io import atomic as runner

    result = RunResult(time=np.array([0.0, 0.1]), columns={"a": np.array([1.0, 2.0])})
    target = runner.write_csv(tmp_path / "case.csv", result)
    before = target.read_bytes()

    def half_then_ctrl_c(fh, *args, **kwargs):  # noqa: ANN001
        fh.write("time,a\n0,1\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(runner.np, "savetxt", half_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        runner.write_csv(target, RunResult(time=np.array([0.0, 0.1, 0.2]), columns={"a": np.zeros(3)}))
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["case.csv"]
    assert oct(target.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_fmi2_error_status_from_do_step(test_fmus, monkeypatch):
    # pythonfmu 0.7 cannot return fmi2Error from do_step (False -> discard, exception -> fatal), so the
    # C doStep of one instance is wrapped to return fmi2Error (3) from t = 0.02 on.
    from pvi_cosim.fmi import fmu as fmu_module

    original_init = fmu_module.FmuInstance.__init__
    calls: list[str] = []

    def init(self, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        original_init(self, *args, **kwargs)
        if self.name == "bad":
            real = self.fast.do_step
            # The master's hot loop passes t as a ctypes.c_double (updated in place).
            self.fast.do_step = lambda c, t, h, flag: (3 if getattr(t, "value", t) >= 0.02 - 1e-12
                                                       else real(c, t, h, flag))
            fmu = self._fmu
            for name in ("terminate", "freeInstance"):
                method = getattr(fmu, name)
                setattr(fmu, name, lambda m=method, n=name: (calls.append(n), m())[1])

    monkeypatch.setattr(fmu_module.FmuInstance, "__init__", init)
    s = System([Component("bad", test_fmus["Faulty"], {"mode": 0}), Component("plant", test_fmus["Accumulator"], {})],
               [Connection(VarRef("plant", "x"), VarRef("bad", "u"))], {}, order=["bad", "plant"])
    r = simulate(s, stop=0.05, step=0.01, record=["bad.y"])
    assert r.status == "failed" and r.failed_at == pytest.approx(0.02)
    assert r.message.startswith("bad: fmi2DoStep(0.02, 0.01) returned error at t = 0.02 s")
    np.testing.assert_allclose(r.time, [0, 0.01, 0.02])
    assert calls == ["freeInstance"]  # after fmi2Error: freed, but not terminated (FMI 2.0 state machine)
