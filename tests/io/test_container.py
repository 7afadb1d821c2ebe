"""The closed-loop container FMU of `export-fmu` (our C runtime, pvi_cosim/toolchain/container) against
`pvi-cosim run`: the same numbers to the bit, in fmpy, in our C host, and (native FMUs) under wine."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from pvi_cosim.app.cli import main
from pvi_cosim.core.errors import BadInput
from pvi_cosim.cosim.master import simulate
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.io.container import export_container_fmu, zoh_input
from pvi_cosim.io.ssp_export import SIGNAL_CONNECTORS
from pvi_cosim.scenario.prepare import prepare, signal_grid
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances
from pvi_cosim.toolchain import native

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
HOST_SOURCE = ROOT / "tests" / "c_host" / "host.c"
PAYLOAD = ["plant.a_p", "plant.v_p", "plant.x_p", "plant.acc_sensor", "controller.V_valve"]
NATIVE_PAYLOAD = ["plant.acc_payload", "plant.vel_payload", "plant.z_payload", "plant.acc_meas_V",
                  "controller.u_valve_V"]
MINIMAL_ENV = {"PATH": "/usr/bin:/bin"}


def _signals(scenario: Scenario) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    m = scenario.model
    t = signal_grid(scenario)
    sources = disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent)
    return t, disturbances.evaluate(sources, t, scenario.where)


def _ours(scenario: Scenario, case: str, record: list[str]) -> dict[str, np.ndarray]:
    """Our master as `pvi-cosim run` calls it (the scenario's algorithm and order, inputs at t0)."""
    m = scenario.model
    _, sigs = _signals(scenario)
    r = simulate(prepare(scenario, [case])[case], start=m.experiment.start, stop=m.experiment.stop,
                 step=m.experiment.step, algorithm=m.experiment.algorithm, signals=sigs, record=record)
    assert r.ok, r.message
    return r.columns


def _in_fmpy(fmu: Path, scenario: Scenario, outputs: list[str], interval: float | None = None) -> dict:
    exp = scenario.model.experiment
    t, sigs = _signals(scenario)
    return fmpy.simulate_fmu(str(fmu), start_time=exp.start, stop_time=exp.stop, step_size=interval or exp.step,
                             output_interval=interval or exp.step, input=zoh_input(t, sigs), output=outputs)


def _moves(values: np.ndarray, name: str) -> None:
    assert float(np.max(np.abs(values))) > 0, f"{name} never moved: the comparison would prove nothing"


# The shipped rig as it is, sensor and ADC noise on (fmpy's runtime was 0.21 V off in V_valve here).
@pytest.mark.parametrize("name, algorithm, stop", [("hammer", "sampled", "2"), ("hammer", "jacobi", "2"),
                                                   ("seismic", "sampled", "1")])
def test_container_equals_our_master_bit_for_bit(tmp_path: Path, name: str, algorithm: str, stop: str) -> None:
    scenario = Scenario.load(SCENARIOS / f"{name}.yaml",
                             [f"experiment.stop={stop}", f"experiment.algorithm={algorithm}"])
    fmu = export_container_fmu(scenario, "tdc", tmp_path / "closed_loop.fmu")
    assert validate_fmu(str(fmu)) == []
    res = _in_fmpy(fmu, scenario, [p.split(".")[1] for p in PAYLOAD])
    ours = _ours(scenario, "tdc", PAYLOAD)
    if name == "seismic":
        assert _signals(scenario)[1]["base_displacement"][0] != 0.0  # the inputs at t0 matter here
    for p in PAYLOAD:
        _moves(ours[p], p)
        np.testing.assert_array_equal(res[p.split(".")[1]], ours[p], err_msg=p)


def test_container_equals_the_csv_of_pvi_cosim_run(tmp_path: Path) -> None:
    args = ["--case", "tdc", "--set", "experiment.stop=1.5"]
    assert main(["run", str(SCENARIOS / "hammer.yaml"), *args, "--out", str(tmp_path / "run"), "--quiet",
                 "--no-plots"]) == 0
    assert main(["export-fmu", str(SCENARIOS / "hammer.yaml"), *args, "-o", str(tmp_path / "cl.fmu")]) == 0
    csv = next((tmp_path / "run").rglob("*.csv"))
    columns = read_csv(csv)  # 17 significant digits: the doubles themselves
    scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=1.5"])
    res = _in_fmpy(tmp_path / "cl.fmu", scenario, [p.split(".")[1] for p in PAYLOAD])
    for p in PAYLOAD:
        column = columns[p]
        _moves(column, p)
        np.testing.assert_array_equal(res[p.split(".")[1]], column, err_msg=p)


def test_longer_communication_steps_take_whole_internal_steps(tmp_path: Path) -> None:
    scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=0.9"])
    fmu = export_container_fmu(scenario, "tdc", tmp_path / "cl.fmu")
    # No input table (fmpy would step to each of its breakpoints): before the blow at 1 s the hammer
    # force is 0 anyway, and the rig's sensor noise keeps the loop moving.
    res = fmpy.simulate_fmu(str(fmu), stop_time=0.9, step_size=0.005, output_interval=0.005, output=["a_p"])
    ours = _ours(scenario, "tdc", ["plant.a_p"])["plant.a_p"]
    assert len(res) == 181
    _moves(ours, "a_p")
    np.testing.assert_array_equal(res["a_p"], ours[::5])


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cc = native.compiler()
    if cc is None or not sys.platform.startswith("linux"):
        pytest.skip("no gcc (linux) to build the C test host")
    exe = tmp_path_factory.mktemp("host") / "host"
    subprocess.run([cc, "-std=c11", "-O1", "-Wall", "-Wextra", "-Werror", f"-I{native.fmi_headers()}", "-o",
                    str(exe), str(HOST_SOURCE), "-ldl"], check=True, capture_output=True, text=True)
    return exe


def _unzip(fmu: Path, dest: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


def _md(fmu_dir: Path) -> fmpy.model_description.ModelDescription:
    return fmpy.read_model_description(str(fmu_dir / "modelDescription.xml"))


def _host_args(fmu_dir: Path, scenario: Scenario, outputs: list[str], table: Path, to_path=str) -> list[str]:  # noqa: ANN001
    md = _md(fmu_dir)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    t, sigs = _signals(scenario)
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    by_connector = {v: k for k, v in SIGNAL_CONNECTORS.items()}
    values = np.column_stack([sigs[by_connector[n]] for n in inputs])
    table.write_text("".join(" ".join(f"{x:.17g}" for x in row) + "\n" for row in values))
    exp = scenario.model.experiment
    steps = round((exp.stop - exp.start) / exp.step)
    return [to_path(fmu_dir), md.coSimulation.modelIdentifier, md.guid, str(steps), repr(exp.step),
            "-i", ",".join(str(vrs[n]) for n in inputs), "-f", to_path(table), "-s", "1",
            "-o", ",".join(str(vrs[n]) for n in outputs)]


def _parse(stdout: str) -> np.ndarray:
    return np.array([[float(x) for x in line.split(",")] for line in stdout.strip().splitlines()[1:]])


def test_container_of_python_fmus_in_our_c_host(host: Path, tmp_path: Path) -> None:
    scenario = Scenario.load(SCENARIOS / "seismic.yaml", ["experiment.stop=0.5"])
    fmu_dir = _unzip(export_container_fmu(scenario, "tdc", tmp_path / "cl.fmu"), tmp_path / "u")
    names = [p.split(".")[1] for p in PAYLOAD]
    done = subprocess.run([str(host), *_host_args(fmu_dir, scenario, names, tmp_path / "in.txt")],
                          env=MINIMAL_ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    rows = _parse(done.stdout)
    ours = _ours(scenario, "tdc", PAYLOAD)
    for j, p in enumerate(PAYLOAD):
        _moves(ours[p], p)
        np.testing.assert_array_equal(rows[:, j + 1], ours[p], err_msg=p)


def _host_fails(host: Path, fmu_dir: Path, extra: list[str], env: dict[str, str] | None = None) -> str:
    md = _md(fmu_dir)
    done = subprocess.run([str(host), str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, "3", "0.001", *extra],
                          env=env or MINIMAL_ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 3, (done.returncode, done.stderr)  # the host's own exit code: it lived on
    return done.stderr


def test_inner_instantiate_failure_is_null_with_the_inner_message(host: Path, tmp_path: Path) -> None:
    scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=0.5"])
    fmu = export_container_fmu(scenario, "tdc", tmp_path / "cl.fmu")
    fmu_dir = _unzip(fmu, tmp_path / "u")
    (fmu_dir / "resources" / "controller" / "resources" / "slavemodule.txt").unlink()
    log = _host_fails(host, fmu_dir, [])
    assert "host: fmi2Instantiate returned NULL" in log
    assert "controller: fmi2Instantiate returned NULL: " in log and "slavemodule.txt" in log
    # in fmpy (in this process) the same is an exception, not an abort
    broken = tmp_path / "broken.fmu"
    shutil.make_archive(str(broken.with_suffix("")), "zip", fmu_dir)
    broken.with_suffix(".zip").rename(broken)
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmpy.simulate_fmu(str(broken), stop_time=0.01)


def test_inner_errors_and_bad_steps_are_fmi_errors(host: Path, tmp_path: Path) -> None:
    scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=0.5"])
    fmu_dir = _unzip(export_container_fmu(scenario, "tdc", tmp_path / "cl.fmu"), tmp_path / "u")
    vrs = {v.name: v.valueReference for v in _md(fmu_dir).modelVariables}
    log = _host_fails(host, fmu_dir, ["-p", f"{vrs['plant.m_p']}=-1"])
    # pythonfmu reports the slave's exception as fmi2Fatal; the container says so and returns fmi2Error
    assert "plant: fmi2ExitInitializationMode returned fmi2Fatal: " in log and "m_p=-1.0 must be > 0" in log
    assert "host: exitInit(c) returned status 3" in log
    md = _md(fmu_dir)
    done = subprocess.run([str(host), str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, "3", "0.0015"],
                          env=MINIMAL_ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 3
    assert "the communication step must be a whole number of the container's steps" in done.stderr


def test_platforms_are_those_every_inner_fmu_has(tmp_path: Path) -> None:
    scenario = Scenario.load(SCENARIOS / "hammer.yaml")
    plant = prepare(scenario, ["tdc"])["tdc"].component("plant").fmu
    linux_only = tmp_path / "PlantLinux.fmu"
    with zipfile.ZipFile(plant) as zin, zipfile.ZipFile(linux_only, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/win64/"):
                zout.writestr(item, zin.read(item))
    both = export_container_fmu(scenario, "tdc", tmp_path / "both.fmu")
    scenario = Scenario.load(SCENARIOS / "hammer.yaml", [f"components.plant.fmu={linux_only}"])
    one = export_container_fmu(scenario, "tdc", tmp_path / "one.fmu")

    def platforms(fmu: Path) -> set[str]:
        with zipfile.ZipFile(fmu) as z:
            return {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/")}

    assert platforms(one) == {"linux64"}
    if native.cross_compiler() is not None:
        assert platforms(both) == {"linux64", "win64"}
    with zipfile.ZipFile(both) as z:
        assert not [n for n in z.namelist() if n.endswith(".zip")]  # fmpy's stray Container.zip is gone


# -- the Python-free closed loop: export-fmu --native ------------------------------------------------------

def test_native_refuses_python_fmus(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["export-fmu", str(SCENARIOS / "hammer_native.yaml"), "--case", "tdc", "--native",
                 "-o", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "components.levelling: export-fmu --native:" in err and "pythonfmu" in err
    with pytest.raises(BadInput):
        export_container_fmu(Scenario.load(SCENARIOS / "hammer.yaml"), "tdc", tmp_path / "y.fmu", native=True)


@pytest.fixture(scope="module")
def native_fmu(native_loop: Scenario, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_container_fmu(native_loop, "tdc", tmp_path_factory.mktemp("nfmu") / "native.fmu", native=True)


def test_native_container_in_fmpy_and_in_our_c_host_without_any_environment(
        native_loop: Scenario, native_fmu: Path, host: Path, tmp_path: Path) -> None:
    assert validate_fmu(str(native_fmu)) == []
    with zipfile.ZipFile(native_fmu) as z:
        assert not [n for n in z.namelist() if n.endswith(".py") or "_python" in n]
    ours = _ours(native_loop, "tdc", NATIVE_PAYLOAD)
    names = [p.split(".")[1] for p in NATIVE_PAYLOAD]
    res = _in_fmpy(native_fmu, native_loop, names)
    fmu_dir = _unzip(native_fmu, tmp_path / "u")
    done = subprocess.run([str(host), *_host_args(fmu_dir, native_loop, names, tmp_path / "in.txt")],
                          env={}, capture_output=True, text=True, timeout=120)  # env -i: no Python anywhere
    assert done.returncode == 0, done.stderr
    rows = _parse(done.stdout)
    for j, p in enumerate(NATIVE_PAYLOAD):
        _moves(ours[p], p)
        np.testing.assert_array_equal(res[names[j]], ours[p], err_msg=p)
        np.testing.assert_array_equal(rows[:, j + 1], ours[p], err_msg=p)


def _wine() -> str | None:
    return shutil.which("wine64") or shutil.which("wine") or (
        "/usr/lib/wine/wine64" if os.access("/usr/lib/wine/wine64", os.X_OK) else None)


def test_native_container_win64_under_wine_equals_linux64(native_loop: Scenario, native_fmu: Path,
                                                          tmp_path: Path) -> None:
    win_cc, wine = native.cross_compiler(), _wine()
    if win_cc is None or wine is None:
        pytest.skip("mingw-w64 and wine are needed (apt-get install gcc-mingw-w64-x86-64 wine64)")
    exe = tmp_path / "host.exe"
    # mingw's own stdio (C99 printf/strtod): %.17g round-trips exactly, as glibc's does
    subprocess.run([win_cc, "-std=c11", "-O1", "-Wall", "-Wextra", "-Werror", "-D__USE_MINGW_ANSI_STDIO=1", "-static",
                    f"-I{native.fmi_headers()}", "-o", str(exe), str(HOST_SOURCE)], check=True)
    fmu_dir = _unzip(native_fmu, tmp_path / "u")
    names = [p.split(".")[1] for p in NATIVE_PAYLOAD]
    env = {**os.environ, "WINEDEBUG": "-all", "WINEPREFIX": str(tmp_path / "wine"),
           "WINEDLLOVERRIDES": "mscoree,mshtml="}
    env.pop("DISPLAY", None)
    args = _host_args(fmu_dir, native_loop, names, tmp_path / "in.txt",
                      to_path=lambda p: "Z:" + str(p).replace("/", "\\"))
    done = subprocess.run([wine, str(exe), *args], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = _parse(done.stdout)
    ours = _ours(native_loop, "tdc", NATIVE_PAYLOAD)
    for j, p in enumerate(NATIVE_PAYLOAD):
        _moves(ours[p], p)
        np.testing.assert_array_equal(rows[:, j + 1], ours[p], err_msg=p)
