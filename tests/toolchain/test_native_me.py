"""NativePviPlant's Model Exchange interface (both interfaces in one FMU) and scenarios/hammer_native_me.yaml.

The ME interface evaluates the same C equations as the co-simulation RK4 step (`deriv`), integrated by
our CVode unit; the sensor chain runs at time events every T_sample = L. So the two differ only by the
integrators' errors: CVode at rtol, RK4 at dt_max = 0.1 ms (below 1e-8 of the peak here). Through the
16-bit ADC (1 LSB = 0.3 mV) a sub-LSB difference can flip a sample by one LSB, which the TDC's jerk
estimate then carries into the valve command; the payload acceleration stays within a small fraction
of its peak (measured over the 8 s run: 1.9e-5 at rtol 1e-6, 4.0e-9 at rtol 1e-9, the ADC output then
identical).
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from pvi_cosim.app.runner import run_scenario
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain import native

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native FMUs")


@pytest.fixture(scope="module")
def plants(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    out = tmp_path_factory.mktemp("me")
    return {fmi: native.build_native_fmu("NativePviPlant", out / f"fmi{fmi}", fmi=fmi) for fmi in (2, 3)}


@pytest.mark.parametrize("fmi", [2, 3])
def test_one_fmu_two_interfaces_validates_and_sources_compile_alone(plants: dict[int, Path], fmi: int,
                                                                      tmp_path: Path) -> None:
    info = FmuInfo(plants[fmi])
    assert info.interfaces == ("co-simulation", "model-exchange")
    md = info.model_description
    assert md.numberOfContinuousStates == 6 and md.numberOfEventIndicators == 0
    assert validate_fmu(str(plants[fmi])) == []
    with zipfile.ZipFile(plants[fmi]) as z:
        z.extractall(tmp_path)
    sources = sorted(str(p) for p in (tmp_path / "sources").glob("*.c"))
    done = subprocess.run([native.compiler(), "-std=c99", "-shared", "-fPIC", "-Wall", "-Wextra", "-Werror",
                           f"-I{native.fmi_headers()}", *sources, "-o", str(tmp_path / "p.so"), "-lm"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_hammer_native_me_is_hammer_native_full_with_the_plant_through_model_exchange() -> None:
    full = Scenario.load(SCENARIOS / "hammer_native_full.yaml").model.model_dump()
    me = Scenario.load(SCENARIOS / "hammer_native_me.yaml").model.model_dump()
    plant = me["components"]["plant"]
    assert plant["interface"] == "model-exchange" and plant["solver"]["method"] == "cvode"
    assert full["components"]["plant"]["interface"] == "auto"  # the FMU has both: co-simulation
    for doc in (full, me):
        doc.pop("name"), doc.pop("description")
        doc["components"]["plant"].pop("interface"), doc["components"]["plant"].pop("solver")
    assert me == full


def _tdc(tmp: Path, name: str, overrides: list[str]) -> dict[str, np.ndarray]:
    sc = Scenario.load(SCENARIOS / name, ["experiment.stop=1.5", *overrides])
    run = run_scenario(sc, tmp / name, cases=["tdc"], progress=False, plots=False)
    (case,) = run.cases
    assert case.result.status == "ok", case.result.message
    return case.result.columns


def test_tdc_result_agrees_with_the_co_simulation_plant(tmp_path: Path) -> None:
    cs = _tdc(tmp_path, "hammer_native_full.yaml", [])
    peak = float(np.max(np.abs(cs["plant.acc_payload"])))
    assert peak > 1.0  # the blow at t = 1 s is inside the compared window
    diff = {}
    for rtol in (1e-6, 1e-9):
        me = _tdc(tmp_path / str(rtol), "hammer_native_me.yaml", [f"components.plant.solver.rtol={rtol}"])
        diff[rtol] = float(np.max(np.abs(me["plant.acc_payload"] - cs["plant.acc_payload"]))) / peak
    # measured 1.9e-5 and 4.0e-9 of the peak over the whole 8 s run (the module docstring says why)
    assert diff[1e-6] <= 1e-4, diff
    assert diff[1e-9] <= 1e-7, diff
    assert diff[1e-9] < diff[1e-6] / 100, diff  # the difference is the integrator's: it follows rtol


def test_fmi3_me_plant_computes_what_the_fmi2_one_does(plants: dict[int, Path], tmp_path: Path) -> None:
    runs = {fmi: _tdc(tmp_path / str(fmi), "hammer_native_me.yaml", [f"components.plant.fmu={plants[fmi]}"])
            for fmi in (2, 3)}
    # the same C code and the same solver calls: the same numbers to the bit
    for name, values in runs[2].items():
        np.testing.assert_array_equal(runs[3][name], values, err_msg=name)


@pytest.mark.parametrize("setting, message", [
    ("components.plant.solver.method=bdf", "components.plant.solver.method: Input should be 'cvode', 'euler' or 'rk4'"),
    ("components.plant.solver.rtol=0", "components.plant.solver.rtol: Input should be greater than 0"),
    ("components.controller.interface=model-exchange",
     "components.controller.interface: FMU has no model-exchange interface (only co-simulation): use interface: auto"),
])
def test_bad_interface_or_solver_is_one_line_exit_2(setting: str, message: str, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from pvi_cosim.app.cli import main

    code = main(["run", str(SCENARIOS / "hammer_native_me.yaml"), "--set", setting, "--quiet", "--no-plots",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.endswith(message) and len(err.splitlines()) == 1, err
