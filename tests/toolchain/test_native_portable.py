"""The native FMUs carry what another platform or tool needs: both platforms' binaries, sources that
compile on their own, and FMI 3.0 twins with the same variables and the same numbers (docs/native.md).
"""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from pvi_cosim.toolchain import native

HEADERS = Path(fmpy.__file__).parent / "c-code"
NAMES = ("NativePviPlant", "NativeTdc")

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native FMUs")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[int, dict[str, Path]]:
    out = tmp_path_factory.mktemp("portable")
    return {fmi: native.build_native(out / f"fmi{fmi}", fmi=fmi) for fmi in (2, 3)}


def _inputs(name: str) -> np.ndarray:
    """A valve square wave and a force pulse for the plant; a two-tone sensor signal for the TDC."""
    t = np.arange(802) * 1e-3
    if name == "NativePviPlant":
        sig = np.zeros(len(t), dtype=[("time", float), ("u_valve_V", float), ("F_dist", float)])
        sig["u_valve_V"] = 2.0 * np.sign(np.sin(2 * np.pi * 3.0 * t))
        sig["F_dist"] = np.where((t >= 0.3) & (t < 0.31), -150.0, 0.0)
    else:
        sig = np.zeros(len(t), dtype=[("time", float), ("acc_meas_V", float)])
        sig["acc_meas_V"] = 0.02 * np.sin(2 * np.pi * 7.0 * t) + 0.01 * np.sin(2 * np.pi * 31.0 * t)
    sig["time"] = t
    return sig


OUT = {"NativePviPlant": ["acc_meas_V", "acc_payload", "z_payload", "p_chamber", "mdot_in", "F_membrane", "m_air"],
       "NativeTdc": ["u_valve_V", "H_hat_V", "u_prime_V", "vel_est", "jerk_est"]}
START = {"NativePviPlant": {"polytropic_chamber": True, "F_hyst": 5.0, "adc_bits": 12},
         "NativeTdc": {"T_sample": 0.002}}


def _simulate(fmu: Path | str, name: str) -> np.ndarray:
    r = simulate_fmu(str(fmu), stop_time=0.8, step_size=1e-3, output_interval=1e-3, input=_inputs(name),
                     start_values=START[name], output=OUT[name], fmi_type="CoSimulation")
    return np.column_stack([r[n] for n in ("time", *OUT[name])])


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", NAMES)
def test_both_platforms_and_sources_are_in_the_fmu(built, fmi: int, name: str) -> None:  # noqa: ANN001
    linux, win64 = native.PLATFORMS[fmi]
    with zipfile.ZipFile(built[fmi][name]) as z:
        files = set(z.namelist())
    assert f"binaries/{linux}/{name}.so" in files
    if native.cross_compiler() is not None:
        assert f"binaries/{win64}/{name}.dll" in files
    source = native.NATIVE[name].source
    assert {f"sources/{source}", f"sources/{name}_vars.h", f"sources/fmi{fmi}_common.h"} <= files
    if fmi == 3:
        assert "sources/buildDescription.xml" in files
    # fmpy reads FMI 2.0's <SourceFiles> and FMI 3.0's buildDescription.xml into the same structure
    md = read_model_description(str(built[fmi][name]))
    assert [c.modelIdentifier for c in md.buildConfigurations] == [name]
    assert md.buildConfigurations[0].sourceFileSets[0].sourceFiles == [source]


@pytest.mark.parametrize("fmi", [2, 3])
@pytest.mark.parametrize("name", NAMES)
def test_sources_compile_alone_and_give_the_same_numbers(built, tmp_path: Path, fmi: int, name: str) -> None:  # noqa: ANN001
    """`cc -shared sources/*.c -I<FMI headers>` in the unzipped FMU, nothing else: no -D flags, no other files.
    Its binary, put in place of the shipped one, computes the same numbers."""
    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(built[fmi][name]) as z:
        z.extractall(unzip)
    shipped = _simulate(unzip, name)
    binary = unzip / "binaries" / native.PLATFORMS[fmi][0] / f"{name}.so"
    binary.unlink()
    sources = sorted(str(p) for p in (unzip / "sources").glob("*.c"))
    cc = native.compiler()
    assert cc is not None
    # gcc on x86-64 makes no FMA without -march, so the default flags round as -ffp-contract=off does
    subprocess.run([cc, "-shared", *sources, f"-I{HEADERS}", "-o", str(binary)], check=True, cwd=tmp_path)
    np.testing.assert_array_equal(_simulate(unzip, name), shipped)
    assert np.ptp(shipped[:, 1]) > 0


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_twin_validates_and_has_the_same_variables(built, name: str) -> None:  # noqa: ANN001
    assert validate_fmu(str(built[3][name])) == []
    md2, md3 = (read_model_description(str(built[fmi][name])) for fmi in (2, 3))
    assert md3.fmiVersion == "3.0" and md3.coSimulation.canGetAndSetFMUstate
    kinds = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
    v2 = {v.name: (kinds[v.type], v.causality, v.variability, v.unit, v.start) for v in md2.modelVariables}
    v3 = {v.name: (v.type, v.causality, v.variability, v.unit, v.start) for v in md3.modelVariables
          if v.causality != "independent"}
    assert v3 == v2
    assert len({v.valueReference for v in md3.modelVariables}) == len(md3.modelVariables)  # unique across types


@pytest.mark.parametrize("name", NAMES)
def test_fmi3_twin_gives_the_fmi2_numbers_under_fmpy(built, name: str) -> None:  # noqa: ANN001
    two, three = _simulate(built[2][name], name), _simulate(built[3][name], name)
    assert two.shape == three.shape == (801, len(OUT[name]) + 1)
    np.testing.assert_allclose(three, two, rtol=1e-12, atol=1e-300)  # same C model under both APIs


def test_fmi_option_of_the_cli(tmp_path: Path) -> None:
    exe = [sys.executable, "-m", "pvi_cosim.app.cli"]
    done = subprocess.run([*exe, "build", "--native", "--fmi", "3", "--out", str(tmp_path)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert read_model_description(str(tmp_path / "NativeTdc.fmu")).fmiVersion == "3.0"
    bad = subprocess.run([*exe, "build", "--fmi", "3"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--fmi 3: only the native FMUs" in bad.stderr


def test_without_the_cross_compiler_linux64_only_and_said_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pvi_cosim.toolchain import build

    monkeypatch.setattr(native, "cross_compiler", lambda: None)
    monkeypatch.setattr(build, "_warned", set())
    with pytest.warns(RuntimeWarning, match="linux64 binaries only: no x86_64-w64-mingw32-gcc") as caught:
        fmus = native.build_native(tmp_path)
    assert len([w for w in caught if "mingw" in str(w.message)]) == 1  # once for both FMUs
    for name, fmu in fmus.items():
        with zipfile.ZipFile(fmu) as z:
            names = z.namelist()
        assert f"binaries/linux64/{name}.so" in names and not any(n.endswith(".dll") for n in names)


def test_fmi3_plant_state_round_trip_and_refusals(built, tmp_path: Path) -> None:  # noqa: ANN001
    """FMI 3.0 get/set/serialize of the FMU state (the C struct and the time), and the setters' rules."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave

    fmu = built[3]["NativePviPlant"]
    md = read_model_description(str(fmu))
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / "u")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU3Slave(guid=md.instantiationToken, unzipDirectory=str(tmp_path / "u"),
                      modelIdentifier="NativePviPlant", instanceName="state")
    slave.instantiate()
    try:
        slave.setBoolean([vr["polytropic_chamber"]], [True])
        slave.setFloat64([vr["acc_noise_rms"], vr["F_hyst"]], [0.01, 5.0])
        slave.enterInitializationMode(startTime=0.0)
        slave.exitInitializationMode()
        outs = [vr["acc_meas_V"], vr["z_payload"], vr["time"]]
        slave.setFloat64([vr["u_valve_V"]], [2.0])
        for k in range(50):
            slave.doStep(k * 1e-3, 1e-3)
        state = slave.getFMUState()
        blob = slave.serializeFMUState(state)

        def run() -> list[list[float]]:
            rows = []
            for k in range(50, 80):
                slave.doStep(k * 1e-3, 1e-3)
                rows.append(slave.getFloat64(outs))
            return rows

        first = run()
        slave.setFMUState(state)
        second = run()
        restored = slave.deserializeFMUState(blob)
        slave.setFMUState(restored)
        third = run()
        assert first == second == third
        assert first[-1][1] > 0.0 and first[-1][2] == pytest.approx(0.08)  # the payload rose; time is restored too
        with pytest.raises(FMICallException, match="fmi3SetFloat64"):
            slave.setFloat64([vr["mass"]], [90.0])  # fixed after initialization
        with pytest.raises(FMICallException, match="fmi3SetFloat64"):
            slave.setFloat64([vr["acc_meas_V"]], [1.0])  # an output
        slave.freeFMUState(state)
        slave.freeFMUState(restored)
    finally:
        slave.freeInstance()


@pytest.mark.parametrize("scenario", ["hammer_native", "hammer_native_full"])
def test_fmi3_twins_under_our_master(built, tmp_path: Path, scenario: str) -> None:  # noqa: ANN001
    """The FMI 3.0 FMUs in place of the FMI 2.0 ones in our master: the same numbers."""
    from pvi_cosim.app.runner import run_scenario
    from pvi_cosim.scenario.schema import Scenario

    scenarios = Path(__file__).resolve().parents[2] / "scenarios"
    overrides = ["experiment.stop=2.5", f"components.plant.fmu={built[3]['NativePviPlant']}"]
    if scenario == "hammer_native":
        overrides.append(f"components.controller.fmu={built[3]['NativeTdc']}")
    cols = {}
    for label, extra in (("fmi2", []), ("fmi3", overrides[1:])):
        sc = Scenario.load(scenarios / f"{scenario}.yaml", [overrides[0], *extra])
        run = run_scenario(sc, tmp_path / label, progress=False, plots=False)
        assert run.status == "ok", [c.message for c in run.cases]
        cols[label] = {c.name: dict(c.result.columns) for c in run.cases}
    for case, columns in cols["fmi2"].items():
        assert np.max(np.abs(columns["plant.acc_payload"])) > 1.0  # the blow happened
        for name, values in columns.items():
            np.testing.assert_allclose(cols["fmi3"][case][name], values, rtol=1e-12, atol=1e-300, err_msg=name)
