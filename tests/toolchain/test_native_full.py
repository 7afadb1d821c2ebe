"""NativePviPlant's full model (polytropic chamber, Dahl hysteresis, RK4 with substeps) against PviPlant
and against the analytic and energy checks tests/test_plant.py makes of PviPlant.

The C code repeats the Python arithmetic operation by operation (-ffp-contract=off), so agreement is
expected to the last bit; the tests allow 1e-9 relative rms (the issue's bound), which only a libm
`pow` differing in the last bit (the polytropic initial pressure) could approach.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from pvi_cosim.app.runner import run_scenario
from pvi_cosim.core.errors import SimulationError
from pvi_cosim.fmi.fmu import FmuInfo, FmuInstance
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain import native
from pvi_cosim.toolchain.build import build_fmu

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native FMUs")

#: PviPlant name -> NativePviPlant name (docs/native.md's table).
NATIVE_NAME = {
    "m_p": "mass", "A_p": "A_eff", "V_t": "V_0", "P0": "p_0", "R_gas": "R_air", "T_gas": "T_air", "n_poly": "kappa",
    "nonlinear_chamber": "polytropic_chamber", "k_d": "k_membrane", "c_d": "c_membrane", "hyst_force": "F_hyst",
    "hyst_stiffness": "k_hyst", "valve_tau": "tau_valve", "valve_K": "K_valve", "valve_limit": "u_valve_max",
    "sensor_sensitivity": "acc_sens", "sensor_noise_rms": "acc_noise_rms", "noise_seed": "noise_seed",
    "adc_bits": "adc_bits", "adc_range": "adc_range", "max_substep": "dt_max", "integrator": "solver",
    "x_p0": "z_payload_0", "V_valve": "u_valve_V", "x_base": "z_base", "v_base": "dz_base", "a_base": "ddz_base",
    "F_d": "F_dist", "acc_sensor": "acc_meas_V", "a_p": "acc_payload", "v_p": "vel_payload", "x_p": "z_payload",
    "P_chamber": "p_chamber", "mdot": "mdot_in", "F_diaphragm": "F_membrane", "m_gas": "m_air",
    "sensor_noise_psd": "acc_noise_density", "noise_bandwidth": "f_noise_bw", "sensor_hp_hz": "f_hp_sensor",
    "conditioning_gain": "gain_cond", "adc_noise_rms": "adc_noise_V", "mode_hz": "f_table_mode",
    "mode_zeta": "zeta_table_mode", "valve_model": "valve_law", "supply_pressure": "p_supply",
    "exhaust_pressure": "p_exhaust", "critical_ratio": "b_crit", "x_rel": "z_rel",
}
OUTPUTS = ["acc_sensor", "a_p", "v_p", "x_p", "x_rel", "P_chamber", "mdot", "F_diaphragm", "m_gas"]
#: hammer.yaml's sensor chain (the realistic rig, docs/calibration.md)
RIG = {"sensor_noise_psd": 1.0e-14, "sensor_hp_hz": 0.0159, "conditioning_gain": 1.0, "adc_noise_rms": 0.000534,
       "adc_bits": 16, "noise_seed": 1}

# Table 2 of the paper, as in tests/test_plant.py.
A, VT, P0, R, T, N, M = 2.518e-3, 2.978e-4, 3.51e5 + 1.01325e5, 286.9, 288.1, 1.4, 87.0  # P0: 3.51 bar gauge
B = N * A**2 * P0 / VT
M_GAS0 = P0 * VT / (R * T)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("full")
    return {"python": build_fmu("PviPlant", out / "py"), "native": native.build_native_fmu("NativePviPlant", out)}


def sim(fmus: dict[str, Path], kind: str, stop: float, h: float = 1e-3, start: dict | None = None,
        inputs: dict | None = None) -> np.ndarray:
    """simulate_fmu on either plant with PviPlant's names (mapped for the native one); fields named as PviPlant's."""
    rename = (lambda n: n) if kind == "python" else NATIVE_NAME.__getitem__
    signal = None
    if inputs:
        t = np.arange(round(stop / h) + 2) * h
        signal = np.zeros(len(t), dtype=[("time", float)] + [(rename(k), float) for k in inputs])
        signal["time"] = t
        for name, f in inputs.items():
            signal[rename(name)] = f(t)
    r = simulate_fmu(str(fmus[kind]), stop_time=stop, step_size=h, output_interval=h, input=signal,
                     start_values={rename(k): v for k, v in (start or {}).items()},
                     output=[rename(n) for n in OUTPUTS])
    # fmpy orders the fields by value reference, not as asked: rename them by name
    r.dtype.names = tuple({rename(n): n for n in OUTPUTS}.get(f, f) for f in r.dtype.names)
    return r


def _rel_rms(a: np.ndarray, b: np.ndarray) -> float:
    scale = np.sqrt(np.mean(a**2))
    return float(np.sqrt(np.mean((a - b) ** 2)) / scale) if scale > 0 else float(np.max(np.abs(a - b)))


def _valve_and_blow() -> dict:
    return {"V_valve": lambda t: 2.0 * np.sign(np.sin(2 * np.pi * 3.0 * t)),
            "F_d": lambda t: np.where((t >= 0.2) & (t < 0.208), -200.0 * np.sin(np.pi * (t - 0.2) / 0.008), 0.0),
            "x_base": lambda t: 1e-4 * np.sin(2 * np.pi * 4.0 * t),
            "v_base": lambda t: 1e-4 * 2 * np.pi * 4.0 * np.cos(2 * np.pi * 4.0 * t),
            "a_base": lambda t: -1e-4 * (2 * np.pi * 4.0) ** 2 * np.sin(2 * np.pi * 4.0 * t)}


@pytest.mark.parametrize("start", [
    {"nonlinear_chamber": True, "hyst_force": 5.0},
    {"nonlinear_chamber": True, "n_poly": 1.0, "x_p0": 2e-3, "max_substep": 3e-4},
    {"hyst_force": 3.0, "hyst_stiffness": 2e5},
    {"integrator": 1, "sensor_noise_rms": 0.01, "noise_seed": 3},
    {"integrator": 2, "adc_bits": 0},
    RIG,
    {**RIG, "sensor_noise_rms": 0.003, "noise_bandwidth": 2000.0, "conditioning_gain": 40.0, "mode_hz": 45.0,
     "mode_zeta": 0.05, "sensor_hp_hz": 2.0},
    {**RIG, "valve_model": 1, "nonlinear_chamber": True, "hyst_force": 5.0},
    # supply and exhaust close to P0 (4.523 bar abs): both flows subsonic at this critical ratio
    {"valve_model": 1, "supply_pressure": 5.2e5, "critical_ratio": 0.3, "exhaust_pressure": 3.9e5},
])
def test_native_plant_equals_python_plant(fmus: dict[str, Path], start: dict) -> None:
    """Every output of the native plant is PviPlant's: same parameters, same inputs (valve, blow, base)."""
    py = sim(fmus, "python", 0.6, start=start, inputs=_valve_and_blow())
    nat = sim(fmus, "native", 0.6, start=start, inputs=_valve_and_blow())
    assert np.ptp(py["x_p"]) > 1e-5 and np.ptp(py["mdot"]) > 0  # the inputs moved the payload and the valve
    for name in OUTPUTS:
        assert _rel_rms(py[name], nat[name]) <= 1e-9, name


def test_nonlinear_chamber_conserves_energy(fmus: dict[str, Path]) -> None:
    """No diaphragm, closed valve: kinetic + gas (P V / (n - 1)) + work against P0 is conserved."""
    r = sim(fmus, "native", 2.0, start={"nonlinear_chamber": True, "k_d": 0.0, "c_d": 0.0, "x_p0": 5e-3})
    x, v, P = r["x_p"], r["v_p"], r["P_chamber"]
    E = 0.5 * M * v**2 + P * (VT + A * x) / (N - 1) + P0 * A * x
    # RK4 with 0.1 ms substeps: its energy drift over 2 s is ~1e-8 of the oscillation energy
    assert np.max(np.abs(E - E[0])) < 1e-6 * 0.5 * B * 5e-3**2
    assert P.max() - P0 > 1.03 * (P0 - P.min())  # stiffer on compression: not the linear chamber
    assert np.all(r["m_gas"] == r["m_gas"][0])


def test_isothermal_mass_balance(fmus: dict[str, Path]) -> None:
    """n = 1: P V = m R T at every step while the valve fills the chamber."""
    r = sim(fmus, "native", 0.5, start={"nonlinear_chamber": True, "n_poly": 1.0, "V_valve": 0.5, "x_p0": 1e-3})
    assert r["m_gas"][-1] > 1.01 * M_GAS0
    # the RK4 truncation of m and of P V differ by ~1e-12 relative; 1e-9 leaves room and still fails on a bug
    assert np.allclose(r["m_gas"], r["P_chamber"] * (VT + A * r["x_p"]) / (R * T), rtol=1e-9, atol=0)


def test_adiabatic_energy_balance_with_inflow(fmus: dict[str, Path]) -> None:
    """n = 1.4 with inflow: d(PV)/dt / (n - 1) = n/(n-1) R T q - P dV/dt, integrated by the trapezoid rule."""
    h = 1e-4
    r = sim(fmus, "native", 0.2, h=h, start={"nonlinear_chamber": True, "V_valve": 0.5, "x_p0": 1e-3})
    P, q, v = r["P_chamber"], r["mdot"], r["v_p"]
    U = P * (VT + A * r["x_p"]) / (N - 1)
    power = N / (N - 1) * R * T * q - P * A * v
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * h)])
    assert U[-1] - U[0] > 1.0
    assert np.max(np.abs((U - U[0]) - integral)) < 1e-4 * (U[-1] - U[0])  # trapezoid error at h = 0.1 ms


def test_dahl_hysteresis_monotonic_branch(fmus: dict[str, Path]) -> None:
    """While the base moves up at constant speed faster than the payload, F_h = Fc (1 - exp(-sigma u / Fc))."""
    Fc, sigma, vb, h = 4.0, 1e5, 0.01, 1e-4
    inputs = {"x_base": lambda t: vb * t, "v_base": lambda t: np.full_like(t, vb), "a_base": lambda t: 0.0 * t}
    r = sim(fmus, "native", 0.04, h=h, start={"hyst_force": Fc, "hyst_stiffness": sigma, "k_d": 0.0, "c_d": 0.0},
            inputs=inputs)
    u = vb * r["time"] - r["x_p"]
    branch = (vb - r["v_p"] > 0) & (r["time"] > 0)
    branch &= np.cumprod(branch | (r["time"] == 0)).astype(bool)  # up to the first reversal
    assert branch.sum() > 100 and r["F_diaphragm"][branch][-1] > 0.9 * Fc
    expected = Fc * (1 - np.exp(-sigma * u[branch] / Fc))
    # RK4 of the Dahl ODE with 0.1 ms substeps against its closed form: ~1e-9 relative
    np.testing.assert_allclose(r["F_diaphragm"][branch], expected, rtol=1e-6, atol=1e-12)


def test_exact_solver_refuses_the_nonlinear_model(fmus: dict[str, Path]) -> None:
    with FmuInstance(FmuInfo(fmus["native"]), "exact") as inst:
        with pytest.raises(SimulationError, match=r"solver=2 \(exact discretization\) needs a linear model"):
            inst.initialize(0.0, None, {"solver": 2, "polytropic_chamber": True})
    with FmuInstance(FmuInfo(fmus["native"]), "collapse") as inst:
        with pytest.raises(SimulationError, match=r"z_payload_0 collapses the chamber volume"):
            inst.initialize(0.0, None, {"polytropic_chamber": True, "z_payload_0": -1.0})


@pytest.mark.parametrize("start, message", [
    ({"valve_law": 2}, r"valve_law=2 must be 0 \(flow-control, q = K V\) or 1 \(orifice\)"),
    ({"valve_law": 1, "p_supply": 3.0e5}, r"the orifice valve needs p_exhaust < p_0 < p_supply"),
    ({"b_crit": 1.0}, r"b_crit=1 must be in \(0, 1\)"),
    ({"gain_cond": 0.0}, r"gain_cond=0 must be > 0"),
    ({"adc_noise_V": -1e-3}, r"adc_noise_V=-0.001 must be >= 0"),
    ({"solver": 2, "valve_law": 1}, r"solver=2 \(exact discretization\) needs a linear model"),
])
def test_new_parameters_are_checked(fmus: dict[str, Path], start: dict, message: str) -> None:
    """The checks PviPlant makes of the sensor chain and the orifice valve, with the native names."""
    with FmuInstance(FmuInfo(fmus["native"]), "bad") as inst:
        with pytest.raises(SimulationError, match=message):
            inst.initialize(0.0, None, start)


def test_chamber_collapse_is_an_error_not_a_crash(fmus: dict[str, Path]) -> None:
    with FmuInstance(FmuInfo(fmus["native"]), "crush") as inst:
        inst.initialize(0.0, None, {"polytropic_chamber": True, "k_membrane": 0.0})
        inst.set_values({"F_dist": -1e6})  # a megaNewton crushes the 0.3 l chamber within a step
        with pytest.raises(SimulationError, match="chamber volume collapsed"):
            for k in range(100):
                inst.do_step(k * 1e-3, 1e-3)


def _scenario_columns(name: str, tmp: Path) -> dict[str, dict[str, np.ndarray]]:
    scenario = Scenario.load(SCENARIOS / f"{name}.yaml", ["experiment.stop=3.0"])
    run = run_scenario(scenario, tmp / name, progress=False, plots=False)
    assert run.status == "ok"
    return {c.name: dict(c.result.columns) for c in run.cases}


def test_hammer_native_full_equals_hammer_full(tmp_path: Path) -> None:
    """The full-model hammer scenario gives the same numbers with the native plant mapped in (3 s of 8)."""
    py = _scenario_columns("hammer_full", tmp_path)
    nat = _scenario_columns("hammer_native_full", tmp_path)
    plant = {f"plant.{k}": f"plant.{v}" for k, v in NATIVE_NAME.items()}
    for case in ("passive", "tdc"):
        assert np.max(np.abs(py[case]["plant.a_p"])) > 1.0  # the blow happened
        for col, values in py[case].items():
            assert _rel_rms(values, nat[case][plant.get(col, col)]) <= 1e-9, (case, col)


def test_hammer_full_differs_from_the_linear_model(tmp_path: Path) -> None:
    """The full model is on: with the Dahl friction the passive blow settles far sooner than hammer.yaml's
    3.16 s (docs/native.md)."""
    scenario = Scenario.load(SCENARIOS / "hammer_full.yaml", ["experiment.stop=3.0"])
    assert scenario is not None
    run = run_scenario(scenario, tmp_path / "f", progress=False, plots=False, cases=["passive"])
    settle = run.cases[0].metrics["settling_time_2pct_s"]
    assert settle is not None and settle < 1.0 and not math.isclose(settle, 3.162, abs_tol=0.01)
