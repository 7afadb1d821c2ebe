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


def _jacobi(scenario: Scenario, case: str) -> dict[str, np.ndarray]:
    m = scenario.model
    t = signal_grid(scenario)
    sigs = disturbances.evaluate(disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent),
                                 t, scenario.where)
    r = simulate(prepare(scenario, [case])[case], start=m.experiment.start, stop=m.experiment.stop,
                 step=m.experiment.step, algorithm="jacobi", signals=sigs, record=PAYLOAD)
    assert r.ok, r.message
    return r.columns


@pytest.mark.optional("OMSimulator is built from its sources (/work/omsim/build.sh); no package installs it")
def test_omsimulator_command_line_runs_our_ssp_as_it_is(tmp_path: Path) -> None:
    exe = omsimulator()
    if exe is None:
        pytest.skip("no OMSimulator executable (set PVI_OMSIMULATOR or build it: /work/omsim/build.sh)")
    # The shipped rig, noise on; self-contained: OMSimulator's command line has no way to drive
    # system inputs, so the disturbances come from the archive's signal-source FMU.
    scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=2", "experiment.algorithm=jacobi"])
    ssp = export_ssp(scenario, "tdc", tmp_path / "hammer.ssp", self_contained=True)
    result = tmp_path / "r.csv"
    done = subprocess.run([exe, str(ssp), "--stopTime=2", "--stepSize=0.001", f"--resultFile={result}",
                           f"--tempDir={tmp_path / 'temp'}"], capture_output=True, text=True, timeout=600,
                          cwd=tmp_path)
    log = done.stdout + done.stderr
    assert done.returncode == 0, log[-3000:]
    assert "error" not in log.lower(), log[-3000:]
    # dependencies="" on every output: OMSimulator finds no algebraic loop to solve
    assert "algebraic loop" not in log.lower(), log[-3000:]
    header = result.read_text().splitlines()[0].split(",")
    data = np.loadtxt(result, delimiter=",", skiprows=1, ndmin=2)
    ours = _jacobi(scenario, "tdc")
    for name in PAYLOAD:
        column = next(i for i, h in enumerate(header) if h.strip('"').endswith(name))
        theirs = data[:, column]
        assert len(theirs) == len(ours[name]), (name, len(theirs), len(ours[name]))
        scale = float(np.max(np.abs(ours[name])))
        assert scale > 0, name
        # OMSimulator sums its steps (t += h): the plant and controller see times a few ulps off
        # t0 + k h, which moves nothing they compute; what differs is the result file's decimals
        # and rounding in that sum. Measured: see docs/ssp.md; the bound is 100x that.
        assert float(np.max(np.abs(theirs - ours[name]))) <= 1e-9 * scale, name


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
