"""Our exports in independent hosts built from their public sources (issue #24; docs/ssp.md):
OpenModelica's OMSimulator imports the SSP as it is, the FMU Compliance Checker passes the FMUs.

Neither tool has a package here (OMSimulator's PyPI package downloads binaries at install time; the
checker has none), so .ci/run does not install them and these tests skip without them. Builds used:
/work/omsim/build.sh (OMSimulator acb56d9d + 3rdParty 1168b8e, about 25 min on 2 cores) and
/work/fmuchk/build.sh (FMUComplianceChecker c704b98 with FMIL 2.0.3). Point PVI_OMSIMULATOR and
PVI_FMUCHECK at the executables to use other builds.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from pvi_cosim.cosim.master import simulate
from pvi_cosim.io.container import export_container_fmu
from pvi_cosim.io.ssp_export import export_ssp
from pvi_cosim.scenario.prepare import prepare, signal_grid
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances
from pvi_cosim.toolchain import build, native

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PAYLOAD = ["plant.a_p", "plant.v_p", "plant.x_p", "plant.acc_sensor", "controller.V_valve"]


def _tool(variable: str, *candidates: str) -> str | None:
    for path in (os.environ.get(variable), *candidates):
        if path and Path(path).is_file() and os.access(path, os.X_OK):
            return path
    return None


def omsimulator() -> str | None:
    return _tool("PVI_OMSIMULATOR", "/work/omsim/install/bin/OMSimulator", shutil.which("OMSimulator") or "")


def fmucheck() -> str | None:
    return _tool("PVI_FMUCHECK", "/work/fmuchk/install/fmuCheck.linux64", shutil.which("fmuCheck.linux64") or "")


def _ours(scenario: Scenario, case: str, record: list[str] = PAYLOAD) -> dict[str, np.ndarray]:
    m = scenario.model
    t = signal_grid(scenario)
    sigs = disturbances.evaluate(disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent),
                                 t, scenario.where)
    r = simulate(prepare(scenario, [case])[case], start=m.experiment.start, stop=m.experiment.stop,
                 step=m.experiment.step, algorithm=m.experiment.algorithm, signals=sigs, record=record)
    assert r.ok, r.message
    return r.columns


def _read_mat(path: Path) -> dict[str, np.ndarray]:
    """A Dymola/OpenModelica result file (names as a char matrix, one column per variable)."""
    mat = scipy.io.loadmat(str(path), chars_as_strings=False)
    names = ["".join(mat["name"][:, i]).rstrip() for i in range(mat["name"].shape[1])]
    out = {}
    for i, name in enumerate(names):
        table, index = int(mat["dataInfo"][0, i]), int(mat["dataInfo"][1, i])
        out[name] = np.sign(index) * mat[f"data_{table or 2}"][abs(index) - 1, :]
    return out


# OMSimulator passes h = (t + step) - t with t summed step by step, a few ulps off the step, into the
# plant's exact discretisation. Measured (largest difference over a_p, v_p, x_p, acc_sensor, V_valve,
# relative to the peak): 5.4e-13 at 1 ms, 7.9e-15 at 2 ms, over 2 s; the bounds are ~20x and ~13x.
@pytest.mark.optional("OMSimulator is built from its sources (/work/omsim/build.sh); no package installs it")
@pytest.mark.parametrize("step, bound", [(0.001, 1e-11), (0.002, 1e-13)])
def test_omsimulator_command_line_runs_our_ssp_as_it_is(tmp_path: Path, step: float, bound: float) -> None:
    exe = omsimulator()
    if exe is None:
        pytest.skip("no OMSimulator executable (set PVI_OMSIMULATOR or build it: /work/omsim/build.sh)")
    # The shipped rig, noise on; self-contained, since OMSimulator's command line has no way to drive
    # system inputs (the disturbances come from the archive's signal-source FMU).
    scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=2", "experiment.algorithm=jacobi",
                                                          f"experiment.step={step}", f"record.interval={step}"])
    ssp = export_ssp(scenario, "tdc", tmp_path / "hammer.ssp", self_contained=True)
    # No --stepSize: for an SSP the command line takes the step from our org.openmodelica annotation
    # only (its --stopTime, default 1 s, overrides DefaultExperiment's stop time, so it is given).
    done = subprocess.run([exe, str(ssp), "--stopTime=2", "--resultFile=r.mat", f"--tempDir={tmp_path}"],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    log = done.stdout + done.stderr
    assert done.returncode == 0, log[-3000:]
    assert re.search(r"info:\s+0 errors", log) or "error" not in log.lower(), log[-3000:]
    assert "warning" not in log.lower(), log[-3000:]  # no "Wrong/deprecated content", no algebraic loop
    res = _read_mat(tmp_path / "r.mat")
    t = res["time"]
    keep = np.append(np.diff(t) > 0, True)  # every time is written twice (before and after the step)
    n = round(2.0 / step) + 1
    t = t[keep][:n]
    np.testing.assert_allclose(t, np.arange(n) * step, rtol=0, atol=1e-12)  # the annotation's step
    ours = _ours(scenario, "tdc")
    for name in PAYLOAD:
        theirs = next(v for k, v in res.items() if k.endswith("." + name))[keep][:n]
        scale = float(np.max(np.abs(ours[name])))
        assert scale > 0, name
        assert float(np.max(np.abs(theirs - ours[name]))) <= bound * scale, name


@pytest.mark.optional("the FMU Compliance Checker is built from its sources (/work/fmuchk/build.sh)")
@pytest.mark.parametrize("what", ["container", "native container", "PviPlant", "TdcController", "NativePviPlant"])
def test_fmu_compliance_checker_reports_nothing(tmp_path: Path, what: str, native_loop: Scenario) -> None:
    exe = fmucheck()
    if exe is None:
        pytest.skip("no fmuCheck.linux64 (set PVI_FMUCHECK or build it: /work/fmuchk/build.sh)")
    if what == "container":
        fmu = export_container_fmu(Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=0.5"]), "tdc",
                                   tmp_path / "cl.fmu")
    elif what == "native container":
        fmu = export_container_fmu(native_loop, "tdc", tmp_path / "native.fmu", native=True)
    elif what.startswith("Native"):
        fmu = native.native_path(what)
    else:
        fmu = build.builtin_path(what)
    (tmp_path / "unzip").mkdir()  # fmuCheck exits 1 without a word when -z names no folder
    done = subprocess.run([exe, "-h", "0.001", "-s", "0.5", "-o", str(tmp_path / "out.csv"), "-z",
                           str(tmp_path / "unzip"), "-e", str(tmp_path / "log.txt"), str(fmu)],
                          capture_output=True, text=True, timeout=600, env={"PATH": "/usr/bin:/bin"})
    log = (tmp_path / "log.txt").read_text() if (tmp_path / "log.txt").is_file() else done.stdout + done.stderr
    assert done.returncode == 0, log[-3000:]
    assert "Simulation finished successfully at time 0.5" in log, log[-3000:]
    summary = re.search(r"FMU reported:\s*(\d+) warning\(s\) and error\(s\)\s*Checker reported:\s*(\d+) Warning\(s\)"
                        r"\s*(\d+) Error\(s\)", log)
    assert summary is not None, log[-3000:]
    assert summary.groups() == ("0", "0", "0"), log[-3000:]


@pytest.mark.optional("OMSimulator is built from its sources (/work/omsim/build.sh); no package installs it")
@pytest.mark.parametrize("kind", ["pythonfmu inside", "native"])
def test_omsimulator_runs_the_container_fmu(tmp_path: Path, kind: str, native_loop: Scenario) -> None:
    """OMSimulator's single-FMU mode leaves the inputs at 0: the hammer's force is 0 before its blow
    at 1 s, so up to there the container's run must be ours, and the rig's noise keeps it moving.
    OMSimulator's summed clock ends 1.1e-13 s short of 2 s and asks for that as a last step, which the
    container takes as the rounding it is."""
    exe = omsimulator()
    if exe is None:
        pytest.skip("no OMSimulator executable (set PVI_OMSIMULATOR or build it: /work/omsim/build.sh)")
    if kind == "native":
        scenario, payload = native_loop, ["plant.acc_payload", "plant.z_payload", "controller.u_valve_V"]
    else:
        scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=2"])
        payload = ["plant.a_p", "plant.x_p", "controller.V_valve"]
    fmu = export_container_fmu(scenario, "tdc", tmp_path / "cl.fmu", native=kind == "native")
    done = subprocess.run([exe, str(fmu), "--stopTime=2", "--stepSize=0.001", "--resultFile=r.mat",
                           f"--tempDir={tmp_path}"], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    log = done.stdout + done.stderr
    assert done.returncode == 0 and "error" not in log.lower(), log[-3000:]
    res = _read_mat(tmp_path / "r.mat")
    keep = np.append(np.diff(res["time"]) > 0, True)
    ours = _ours(scenario, "tdc", payload)
    for name in payload:
        theirs = next(v for k, v in res.items() if k.endswith(name.split(".")[1]))[keep][:1000]
        assert float(np.max(np.abs(ours[name][:1000]))) > 0, name
        np.testing.assert_array_equal(theirs, ours[name][:1000], err_msg=name)
