"""The native C FMUs (fmus/native, pvi_cosim/toolchain/native.py) against the Python ones.

The hammer scenarios with a native plant, a native controller or both must reproduce the all-Python
run of hammer.yaml on the realistic rig (sensor chain and levelling on): payload acceleration, sensor signal,
displacement, valve and levelling commands within 1e-9 relative rms, the same 2 % settling time to the ms;
the plant's noise generator must reproduce Python's random.gauss; both FMUs must pass fmpy's
validation and support FMU state get/set and serialization.
"""

from __future__ import annotations

import math
import random
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.validation import validate_fmu

from pvi_cosim.app.runner import run_scenario
from pvi_cosim.core.errors import BadInput, SimulationError
from pvi_cosim.fmi.fmu import FmuInfo, FmuInstance
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain import native
from pvi_cosim.toolchain.build import build_fmu

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native FMUs")


@pytest.fixture(scope="module")
def native_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return native.build_native(tmp_path_factory.mktemp("native_fmus"))


def test_build_is_cached_and_self_contained(native_fmus: dict[str, Path]) -> None:
    for name, fmu in native_fmus.items():
        stamp = fmu.with_name(fmu.name + ".sha256")
        assert stamp.read_text().strip() == native.source_hash(name)
        before = fmu.stat().st_mtime_ns
        assert native.build_native_fmu(name, fmu.parent) == fmu
        assert fmu.stat().st_mtime_ns == before  # cache hit: not rebuilt
        with zipfile.ZipFile(fmu) as z:
            names = z.namelist()
        assert f"binaries/linux64/{name}.so" in names
        assert not any(n.endswith(".py") or "python" in n.lower() for n in names)


@pytest.mark.parametrize("name", ["NativePviPlant", "NativeTdc"])
def test_fmpy_validate_is_clean(native_fmus: dict[str, Path], name: str) -> None:
    assert validate_fmu(str(native_fmus[name])) == []
    md = read_model_description(str(native_fmus[name]))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert all(v.unit for v in md.modelVariables if v.type == "Real")


def test_unknown_native_name() -> None:
    with pytest.raises(BadInput, match="native FMUs are NativePviPlant, NativeTdc"):
        native.build_native_fmu("NativeNothing")


def _relative_rms(a: np.ndarray, b: np.ndarray) -> float:
    """rms(a - b) / rms(a); the plain rms of the difference where a is all zeros (the passive valve)."""
    scale = np.sqrt(np.mean(a**2))
    diff = np.sqrt(np.mean((a - b) ** 2))
    return float(diff / scale) if scale > 0 else float(diff)


#: The columns compared, under hammer.yaml's names and the native scenarios' (plant, controller).
COLUMNS = {"plant.a_p": "plant.acc_payload", "plant.acc_sensor": "plant.acc_meas_V", "plant.x_p": "plant.z_payload",
           "controller.V_valve": "controller.u_valve_V", "levelling.V_level": "levelling.V_level"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, tuple[dict, float | None]]]:
    """Each hammer scenario on the realistic rig (sensor chain, levelling), 5.5 s (the passive case settles
    3.2 s after the blow at 1 s): the compared columns and the settling time."""
    out: dict[str, dict[str, tuple[dict, float | None]]] = {}
    for name in ("hammer", "hammer_native_plant", "hammer_native_controller", "hammer_native"):
        scenario = Scenario.load(SCENARIOS / f"{name}.yaml", ["experiment.stop=5.5"])
        run = run_scenario(scenario, tmp_path_factory.mktemp(name), progress=False, plots=False,
                           cases=["passive", "tdc"])
        assert run.status == "ok"
        out[name] = {}
        for c in run.cases:
            cols = c.result.columns
            picked = {py: np.asarray(cols[py] if py in cols else cols[nat]) for py, nat in COLUMNS.items()}
            out[name][c.name] = (picked, c.metrics.get("settling_time_2pct_s"))
    return out


@pytest.mark.parametrize("name", ["hammer_native_plant", "hammer_native_controller", "hammer_native"])
@pytest.mark.parametrize("case", ["passive", "tdc"])
def test_native_scenarios_agree_with_python(runs, name: str, case: str) -> None:  # noqa: ANN001
    ref, settle_ref = runs["hammer"][case]
    cols, settle = runs[name][case]
    assert np.max(np.abs(ref["plant.a_p"])) > 1.0  # the blow did happen
    if case == "tdc":
        assert np.ptp(ref["levelling.V_level"]) > 1e-3  # the levelling loop acts on the controller
    # the sensor chain is on: the converter noise (0.53 mV rms, 1.75 LSB) is in the signal before the blow
    before = slice(100, 900)
    assert np.std(ref["plant.acc_sensor"][before]) > 3e-4
    for col, values in ref.items():
        assert cols[col].shape == values.shape, col
        # the same arithmetic in C and Python and the same noise sequence (measured: bit-identical); 1e-9 is
        # the bound, room for a libm log/sin/cos differing in the last bit of a noise draw
        assert _relative_rms(values, cols[col]) <= 1e-9, (col, _relative_rms(values, cols[col]))
    if settle_ref is None:
        assert settle is None
    else:
        assert round(settle * 1000) == round(settle_ref * 1000)
    if case == "passive":
        assert settle_ref is not None and 2.0 < settle_ref < 4.0


@pytest.mark.parametrize("name", ["hammer_native_plant", "hammer_native"])
def test_native_plant_is_the_exact_passive_response(name: str, passive_hammer, tmp_path: Path) -> None:  # noqa: ANN001
    # The anchor of the native chain: agreeing with the Python runs is not enough, both could be wrong.
    scenario = Scenario.load(SCENARIOS / f"{name}.yaml", ["experiment.stop=1.5"])
    run = run_scenario(scenario, tmp_path, progress=False, plots=False, cases=["passive"])
    r = run.cases[0].result
    passive_hammer(r.time, r.columns["plant.z_payload"], r.columns["plant.vel_payload"])


def _slave(fmu: Path, tmp: Path, name: str) -> tuple[FMU2Slave, dict[str, int]]:
    md = read_model_description(str(fmu))
    unzip = tmp / name
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unzip)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
    slave.instantiate(callbacks=_CALLBACKS)
    return slave, {v.name: v.valueReference for v in md.modelVariables}


def _log(_env: object, _instance: bytes, status: int, _category: bytes, message: bytes) -> None:
    LOG.append(f"{status}: {message.decode()}")


# fmpy's logger proxy keeps one Python logger per process: the callbacks of an FmuInstance closed by an
# earlier test would be called (and crash) through fmpy's default callbacks, so these slaves bring theirs.
LOG: list[str] = []
_LOGGER = fmi2CallbackLoggerTYPE(_log)
_CALLBACKS = fmi2CallbackFunctions()
_CALLBACKS.logger = _LOGGER
_CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
_CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)


def _plant_run(fmu: Path, tmp: Path, names: dict[str, str], params: dict[str, float], seed: int,
               steps: int = 600) -> np.ndarray:
    """Run a plant with a valve square wave and a force pulse; rows of (acc sensor, a_p, P)."""
    slave, vr = _slave(fmu, tmp, fmu.stem)
    try:
        slave.setupExperiment(startTime=0.0)
        for key, value in params.items():
            slave.setReal([vr[names[key]]], [value])
        slave.setInteger([vr[names["noise_seed"]]], [seed])
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        outs = [vr[names[k]] for k in ("acc_sensor", "a_p", "P_chamber")]
        ins = [vr[names[k]] for k in ("V_valve", "F_d")]
        rows = [slave.getReal(outs)]
        for k in range(steps):
            v = 3.0 if (k // 100) % 2 else -3.0
            slave.setReal(ins, [v, 50.0 if 200 <= k < 210 else 0.0])
            slave.doStep(k * 1e-3, 1e-3)
            rows.append(slave.getReal(outs))
        slave.terminate()
    finally:
        slave.freeInstance()
    return np.array(rows)


PY_NAMES = {k: k for k in ("acc_sensor", "a_p", "P_chamber", "V_valve", "F_d", "noise_seed", "sensor_noise_rms")}
NATIVE_NAMES = {"acc_sensor": "acc_meas_V", "a_p": "acc_payload", "P_chamber": "p_chamber", "V_valve": "u_valve_V",
                "F_d": "F_dist", "noise_seed": "noise_seed", "sensor_noise_rms": "acc_noise_rms"}


def test_plant_noise_matches_python_random(native_fmus: dict[str, Path], tmp_path: Path) -> None:
    """With noise on, the native plant's sensor equals the Python plant's: same MT19937 and gauss()."""
    py = _plant_run(build_fmu("PviPlant", tmp_path / "py"), tmp_path, PY_NAMES, {"sensor_noise_rms": 0.01}, seed=7)
    nat = _plant_run(native_fmus["NativePviPlant"], tmp_path, NATIVE_NAMES, {"sensor_noise_rms": 0.01}, seed=7)
    np.testing.assert_array_equal(nat, py)
    clean = _plant_run(native_fmus["NativePviPlant"], tmp_path, NATIVE_NAMES, {"sensor_noise_rms": 0.0}, seed=7)
    noise = nat[:, 0] - clean[:, 0]
    assert 0.005 < float(np.std(noise)) < 0.02  # the noise is there, at its rms (0.01 V, quantized)
    # And the first draws are Python's own: reset consumes one gauss() at t = 0.
    rng = random.Random(7)
    lsb = 20.0 / 2**16
    assert nat[0, 0] == round((0.0 + rng.gauss(0.0, 0.01)) / lsb) * lsb


def test_native_plant_state_roundtrip(native_fmus: dict[str, Path], tmp_path: Path) -> None:
    slave, vr = _slave(native_fmus["NativePviPlant"], tmp_path, "state")
    try:
        slave.setupExperiment(startTime=0.0)
        slave.setReal([vr["acc_noise_rms"]], [0.01])
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        outs = [vr["acc_meas_V"], vr["z_payload"]]
        slave.setReal([vr["u_valve_V"]], [2.0])
        for k in range(50):
            slave.doStep(k * 1e-3, 1e-3)
        state = slave.getFMUState()
        blob = slave.serializeFMUstate(state)
        first = [slave.getReal(outs) for k in range(50, 80) if slave.doStep(k * 1e-3, 1e-3) is None]
        slave.setFMUState(state)
        second = [slave.getReal(outs) for k in range(50, 80) if slave.doStep(k * 1e-3, 1e-3) is None]
        restored = slave.deSerializeFMUstate(blob)
        slave.setFMUState(restored)
        third = [slave.getReal(outs) for k in range(50, 80) if slave.doStep(k * 1e-3, 1e-3) is None]
        assert first == second == third
        assert first[-1][1] > 0.0
        slave.freeFMUState(state)
        slave.freeFMUState(restored)
    finally:
        slave.freeInstance()


def test_native_tdc_state_roundtrip_and_sample_clock(native_fmus: dict[str, Path], tmp_path: Path) -> None:
    slave, vr = _slave(native_fmus["NativeTdc"], tmp_path, "tdc")
    try:
        slave.setupExperiment(startTime=0.0)
        slave.setReal([vr["T_sample"]], [2e-3])
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        values = []
        for k in range(40):
            slave.setReal([vr["acc_meas_V"]], [0.01 * math.sin(0.3 * k)])
            slave.doStep(k * 1e-3, 1e-3)
            values.append(slave.getReal([vr["u_valve_V"]])[0])
            if k == 19:
                state = slave.getFMUState()
        # sampled every other step: the command is held in between
        assert all(values[k] == values[k + 1] for k in range(0, 40, 2)) and len(set(values)) > 10
        slave.setFMUState(state)
        again = []
        for k in range(20, 40):
            slave.setReal([vr["acc_meas_V"]], [0.01 * math.sin(0.3 * k)])
            slave.doStep(k * 1e-3, 1e-3)
            again.append(slave.getReal([vr["u_valve_V"]])[0])
        assert again == values[20:]
        slave.freeFMUState(state)
    finally:
        slave.freeInstance()


def test_native_plant_refuses_bad_parameters(native_fmus: dict[str, Path]) -> None:
    with FmuInstance(FmuInfo(native_fmus["NativePviPlant"]), "bad") as inst:
        with pytest.raises(SimulationError, match=r"invalid NativePviPlant parameters: mass=-1 must be > 0"):
            inst.initialize(0.0, None, {"mass": -1.0, "adc_bits": 16})
    with FmuInstance(FmuInfo(native_fmus["NativePviPlant"]), "bits") as inst:
        with pytest.raises(SimulationError, match=r"adc_bits=40 must be in 0\.\.32"):
            inst.initialize(0.0, None, {"adc_bits": 40})


def test_fixed_parameter_cannot_change_after_init(native_fmus: dict[str, Path]) -> None:
    with FmuInstance(FmuInfo(native_fmus["NativePviPlant"]), "fixed") as inst:
        inst.initialize(0.0, None, {"mass": 90.0})
        with pytest.raises(SimulationError, match="mass is a fixed parameter"):
            inst.set_values({"mass": 80.0})
        inst.set_values({"k_membrane": 30000.0})  # tunable: taken at the next step
        inst.do_step(0.0, 1e-3)
        with pytest.raises(SimulationError, match="acc_meas_V is an output"):
            inst.set_values({"acc_meas_V": 1.0})


def test_native_tdc_hand_sequence_at_zeta_one_half(native_fmus: dict[str, Path]) -> None:
    # tests/test_controller.py's hand sequence at zeta = 0.5 (K_D = 2 zeta w_n = 100, K_P = 10^4):
    # the native chain on its own reference, not only equal to the Python FMU.
    acc = [2.0 * a for a in (0.0, 1.0, 1.0, 0.5, 0.0)]
    times = np.arange(len(acc) + 1) * 1e-3
    signal = np.array(list(zip(times, [*acc, acc[-1]], strict=True)), dtype=[("time", float), ("acc_meas_V", float)])
    res = fmpy.simulate_fmu(str(native_fmus["NativeTdc"]), stop_time=times[-1], step_size=1e-3, output_interval=1e-3,
                            input=signal, output=["u_valve_V", "u_dyn_V", "H_hat_V"],
                            start_values={"M_bar_prime": 0.5, "zeta_des": 0.5, "f_des": 100.0 / (2 * math.pi),
                                          "f_leak": 0.0, "tau_valve": 0.002, "acc_sens": 2.0, "u_max": 1e4})
    np.testing.assert_allclose(res["u_dyn_V"][1:], [0.0, -52.5, -57.5, -36.25, -12.5], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res["H_hat_V"][1:], [0.0, -500.0, -552.5, -360.0, -146.25], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(res["u_valve_V"][1:], [0.0, -1657.5, -725.0, 31.25, 316.25], rtol=1e-9, atol=1e-9)
