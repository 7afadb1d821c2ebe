"""Tests of the PviPlant FMU and its physics module against analytic results."""

from __future__ import annotations

import ctypes
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException, calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Discard,
    fmi2Error,
    fmi2Fatal,
)
from fmpy.logging import addLoggerProxy
from fmpy.validation import validate_fmu

from pvi_cosim.toolchain.build import build_fmu

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "fmus" / "pvi_plant"))
import pvi_plant_model as pm  # noqa: E402

# Table 2 of the paper.
# P0 absolute: the table's 3.51 bar is a gauge reading (docs/plant.md, "P0: gauge, not absolute").
M, A, VT, P0, R, T, N = 87.0, 2.518e-3, 2.978e-4, 3.51e5 + 1.01325e5, 286.9, 288.1, 1.4
B = N * A**2 * P0 / VT  # pneumatic stiffness [N/m]
M_GAS0 = P0 * VT / (R * T)
SENS = 10.0 / 9.80665
LSB16 = 20.0 / 2**16
OUTPUTS = ["acc_sensor", "a_p", "v_p", "x_p", "P_chamber", "mdot", "F_diaphragm", "m_gas"]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory) -> str:
    return str(build_fmu("PviPlant", tmp_path_factory.mktemp("plant"), force=True))


def sim(fmu, stop, h=1e-3, start=None, inputs=None):
    """Run the FMU with fixed communication step h; inputs: {name: f(t)} sampled on the step grid."""
    signal = None
    if inputs:
        t = np.arange(round(stop / h) + 2) * h
        signal = np.zeros(len(t), dtype=[("time", float)] + [(k, float) for k in inputs])
        signal["time"] = t
        for name, f in inputs.items():
            signal[name] = f(t)
    return simulate_fmu(
        fmu,
        stop_time=stop,
        step_size=h,
        output_interval=h,
        start_values=start or {},
        input=signal,
        output=OUTPUTS,
    )


def zero_crossing_frequency(t, x):
    idx = np.nonzero(np.sign(x[:-1]) * np.sign(x[1:]) < 0)[0]
    tc = t[idx] - x[idx] * (t[idx + 1] - t[idx]) / (x[idx + 1] - x[idx])
    return (len(tc) - 1) / 2.0 / (tc[-1] - tc[0])


# 1 ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "start",
    [{}, {"integrator": 1}, {"nonlinear_chamber": True}, {"nonlinear_chamber": True, "hyst_force": 5.0}],
)
def test_static_equilibrium_is_exact(fmu, start):
    r = sim(fmu, 0.5, start=start)
    for name in ("acc_sensor", "a_p", "v_p", "x_p", "mdot", "F_diaphragm"):
        assert np.all(r[name] == 0.0), name
    assert np.all(r["P_chamber"] == P0)
    assert np.allclose(r["m_gas"], M_GAS0, rtol=1e-15, atol=0)


# 2 ------------------------------------------------------------------------------------------


def test_pneumatic_natural_frequency(fmu):
    f_expected = math.sqrt(N * A**2 * P0 / (VT * M)) / (2 * math.pi)  # 1.745 Hz
    assert pm.PlantModel({"k_d": 0.0}).natural_frequency == pytest.approx(f_expected, rel=1e-12)
    r = sim(fmu, 6.0, start={"k_d": 0.0, "c_d": 0.0, "x_p0": 1e-5})
    f = zero_crossing_frequency(r["time"], r["x_p"])
    # Exact discretization: the error is the linear interpolation of the zero crossings between
    # the 1 ms samples, measured 5.9e-10.
    assert f == pytest.approx(f_expected, rel=3e-9)
    # undamped: the amplitude stays; the largest sample misses the crest by at most half a step,
    # measured 1.8e-6 below it.
    assert np.max(np.abs(r["x_p"][-1500:])) == pytest.approx(1e-5, rel=1e-5)


@pytest.mark.parametrize("integrator", [0, 1])
def test_natural_frequency_with_diaphragm_stiffness(fmu, integrator):
    kd = 30000.0
    f_expected = math.sqrt((B + kd) / M) / (2 * math.pi)
    r = sim(fmu, 4.0, start={"k_d": kd, "c_d": 0.0, "x_p0": 1e-5, "integrator": integrator})
    # Zero crossings interpolated linearly between 1 ms samples: measured -3.0e-9 for the exact
    # discretization and for RK4 (its substeps are far below that).
    assert zero_crossing_frequency(r["time"], r["x_p"]) == pytest.approx(f_expected, rel=1e-8)


# 3 ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cd", [200.0, 600.0])
def test_free_decay_damping_ratio(fmu, cd):
    kd = 30000.0
    k = B + kd
    zeta = cd / (2 * math.sqrt(k * M))
    r = sim(fmu, 3.0, start={"k_d": kd, "c_d": cd, "x_p0": 1e-4})
    x = r["x_p"]
    peaks = [i for i in range(1, len(x) - 1) if x[i] > x[i - 1] and x[i] >= x[i + 1] and x[i] > 0]
    assert len(peaks) >= 4
    delta = math.log(x[peaks[0]] / x[peaks[3]]) / 3
    zeta_measured = delta / math.sqrt(4 * math.pi**2 + delta**2)
    # The peaks are the largest 1 ms samples, not the crests: measured -1.2e-5 (c_d = 200) and
    # +1.1e-5 (600) relative. A c_d off by 2 % is 2e-2.
    assert zeta_measured == pytest.approx(zeta, rel=5e-5)


# 4 ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("integrator", [0, 1])
@pytest.mark.parametrize("volts, effective", [(2.0, 2.0), (-3.5, -3.5), (15.0, 10.0), (-25.0, -10.0)])
def test_valve_step_response(fmu, integrator, volts, effective):
    K, tau = 1e-4, 0.005
    r = sim(fmu, 0.1, start={"V_valve": volts, "integrator": integrator})
    expected = K * effective * (1 - np.exp(-r["time"] / tau))
    assert np.allclose(r["mdot"], expected, rtol=1e-8, atol=1e-15)
    assert r["mdot"][-1] == pytest.approx(K * effective, rel=1e-8)


def test_valve_gain_and_lag_are_parameters(fmu):
    r = sim(fmu, 0.05, start={"V_valve": 1.0, "valve_K": 3e-4, "valve_tau": 0.01, "valve_limit": 0.5})
    assert np.allclose(r["mdot"], 3e-4 * 0.5 * (1 - np.exp(-r["time"] / 0.01)), rtol=1e-8, atol=1e-15)


# 5 ------------------------------------------------------------------------------------------


def test_nonlinear_chamber_conserves_energy(fmu):
    r = sim(fmu, 2.0, start={"nonlinear_chamber": True, "k_d": 0.0, "c_d": 0.0, "x_p0": 5e-3})
    x, v, P = r["x_p"], r["v_p"], r["P_chamber"]
    V = VT + A * x
    E = 0.5 * M * v**2 + P * V / (N - 1) + P0 * A * x
    scale = 0.5 * B * 5e-3**2  # oscillation energy
    assert np.max(np.abs(E - E[0])) < 1e-6 * scale
    # large amplitude: asymmetric (stiffer on compression, P0 (V_t/V)^n) -> not the linear model
    assert P.max() - P0 > 1.03 * (P0 - P.min())
    assert -x.min() < 0.98 * x.max()
    assert np.all(r["m_gas"] == r["m_gas"][0])


def test_isothermal_mass_balance(fmu):
    start = {"nonlinear_chamber": True, "n_poly": 1.0, "V_valve": 0.5, "x_p0": 1e-3}
    r = sim(fmu, 0.5, start=start)
    V = VT + A * r["x_p"]
    assert r["m_gas"][-1] > 1.01 * M_GAS0
    assert np.allclose(r["m_gas"], r["P_chamber"] * V / (R * T), rtol=1e-9, atol=0)


def test_adiabatic_energy_balance_with_inflow(fmu):
    h = 1e-4
    r = sim(fmu, 0.2, h=h, start={"nonlinear_chamber": True, "V_valve": 0.5, "x_p0": 1e-3})
    P, q, v = r["P_chamber"], r["mdot"], r["v_p"]
    V = VT + A * r["x_p"]
    U = P * V / (N - 1)
    power = N / (N - 1) * R * T * q - P * A * v
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * h)])
    assert U[-1] - U[0] > 1.0  # J: the inflow matters
    assert np.max(np.abs((U - U[0]) - integral)) < 1e-4 * (U[-1] - U[0])


# 6 ------------------------------------------------------------------------------------------


def test_nonlinear_matches_linear_for_small_amplitude(fmu):
    def base(t):
        return 2e-6 * np.sin(2 * np.pi * 2.0 * t)

    inputs = {
        "V_valve": lambda t: 0.02 * np.sin(2 * np.pi * 5.0 * t),
        "x_base": base,
        "v_base": lambda t: 2e-6 * 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t),
        "a_base": lambda t: -2e-6 * (2 * np.pi * 2.0) ** 2 * np.sin(2 * np.pi * 2.0 * t),
    }
    lin = sim(fmu, 2.0, start={"x_p0": 1e-5}, inputs=inputs)
    non = sim(fmu, 2.0, start={"x_p0": 1e-5, "nonlinear_chamber": True}, inputs=inputs)
    for name in ("x_p", "a_p"):
        err = np.sqrt(np.mean((non[name] - lin[name]) ** 2)) / np.sqrt(np.mean(lin[name] ** 2))
        assert err < 0.01, name
    dp_lin, dp_non = lin["P_chamber"] - P0, non["P_chamber"] - P0
    assert np.sqrt(np.mean((dp_non - dp_lin) ** 2)) < 0.01 * np.sqrt(np.mean(dp_lin**2))


# 7 ------------------------------------------------------------------------------------------


def _polynomial_inputs():
    ab = 0.02
    return {
        "V_valve": lambda t: np.full_like(t, 0.05),
        "F_d": lambda t: np.full_like(t, 2.0),
        "x_base": lambda t: 0.5 * ab * t**2,
        "v_base": lambda t: ab * t,
        "a_base": lambda t: np.full_like(t, ab),
    }


@pytest.fixture(scope="module")
def step_runs(fmu):
    runs = {}
    for integrator in (0, 1):
        for h in (1e-4, 1e-3, 5e-3):
            r = sim(fmu, 0.5, h=h, start={"x_p0": 2e-5, "integrator": integrator}, inputs=_polynomial_inputs())
            keep = np.isclose(np.round(r["time"] / 5e-3) * 5e-3, r["time"], rtol=0, atol=1e-9)
            runs[integrator, h] = r[keep]
    return runs


@pytest.mark.parametrize("integrator, rtol", [(0, 1e-9), (1, 1e-7)])
def test_step_size_independence(step_runs, integrator, rtol):
    ref = step_runs[integrator, 1e-4]
    assert len(ref) == 101
    for h in (1e-3, 5e-3):
        r = step_runs[integrator, h]
        assert np.allclose(r["time"], ref["time"], rtol=0, atol=1e-9)
        for name in ("x_p", "v_p", "a_p", "mdot", "m_gas"):
            scale = np.max(np.abs(ref[name]))
            assert np.max(np.abs(r[name] - ref[name])) <= rtol * scale, (h, name)
        assert np.max(np.abs(r["P_chamber"] - ref["P_chamber"])) <= rtol * np.ptp(ref["P_chamber"])


def test_exact_matches_rk4(step_runs):
    ex, rk = step_runs[0, 1e-3], step_runs[1, 1e-3]
    for name in ("x_p", "v_p", "a_p", "mdot"):
        assert np.max(np.abs(ex[name] - rk[name])) <= 1e-7 * np.max(np.abs(ex[name])), name


def test_variable_step_sizes_model():
    """Irregular steps (each a new cached transition) reproduce the uniform run exactly."""
    params = {"x_p0": 1e-5}
    uniform, irregular = pm.PlantModel(params), pm.PlantModel(params)
    inputs = (0.1, 0.0, 0.0, 0.0, 1.0)
    for k in range(100):
        uniform.step(k * 1e-3, 1e-3, inputs)
    t = 0.0
    for h in [3e-4, 7e-4] * 100:
        irregular.step(t, h, inputs)
        t += h
    assert irregular.x_p == pytest.approx(uniform.x_p, rel=1e-10)
    assert irregular.mdot == pytest.approx(uniform.mdot, rel=1e-10)


def test_expm_against_closed_form():
    # rotation generator and a Jordan block
    w = 3.0
    e = pm.expm([[0.0, w], [-w, 0.0]])
    assert e[0][0] == pytest.approx(math.cos(w), abs=1e-14)
    assert e[0][1] == pytest.approx(math.sin(w), abs=1e-14)
    e = pm.expm([[-2.0, 1.0], [0.0, -2.0]])
    assert e[0][1] == pytest.approx(math.exp(-2.0), rel=1e-14)
    assert e[1][0] == 0.0


# 8 ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("f", [1.0, 3.0, 10.0])
def test_base_transmissibility(fmu, f):
    kd, cd, X = 30000.0, 1000.0, 1e-4
    w = 2 * np.pi * f
    inputs = {
        "x_base": lambda t: X * np.sin(w * t),
        "v_base": lambda t: X * w * np.cos(w * t),
        "a_base": lambda t: -X * w**2 * np.sin(w * t),
    }
    r = sim(fmu, 4.0, start={"k_d": kd, "c_d": cd}, inputs=inputs)
    sel = r["time"] >= 2.0 - 1e-9
    t, x = r["time"][sel][:-1], r["x_p"][sel][:-1]  # exactly 2 s = whole periods
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    (a, b, _c), *_ = np.linalg.lstsq(basis, x, rcond=None)
    measured = complex(a, b) / X  # x = Im(Z e^{jwt}) with Z = a + j b
    s = 1j * w
    k = B + kd
    expected = (k + cd * s) / (M * s**2 + cd * s + k)
    assert abs(measured) == pytest.approx(abs(expected), rel=2e-3)
    assert np.angle(measured) == pytest.approx(np.angle(expected), abs=5e-3)


# 9 ------------------------------------------------------------------------------------------


def test_accelerometer_sensitivity(fmu):
    r = sim(fmu, 0.3, start={"F_d": 5.0, "adc_bits": 0})
    assert r["a_p"][0] == pytest.approx(5.0 / M, rel=1e-14)
    assert r["acc_sensor"][0] == pytest.approx(SENS * 5.0 / M, rel=1e-14)
    assert np.allclose(r["acc_sensor"], SENS * r["a_p"], rtol=1e-13, atol=1e-15)


def test_accelerometer_quantization(fmu):
    r = sim(fmu, 0.5, start={"F_d": 5.0})
    codes = r["acc_sensor"] / LSB16
    assert np.allclose(codes, np.round(codes), rtol=0, atol=1e-9)
    assert len(np.unique(codes)) > 20
    assert np.max(np.abs(r["acc_sensor"] - SENS * r["a_p"])) <= LSB16 / 2 * (1 + 1e-9)
    coarse = sim(fmu, 0.1, start={"F_d": 5.0, "adc_bits": 4})
    assert set(np.unique(coarse["acc_sensor"] / 1.25)) <= set(range(-8, 8))


@pytest.mark.parametrize("bits, high", [(16, 10.0 - LSB16), (0, 10.0)])
def test_accelerometer_clipping(fmu, bits, high):
    up = sim(fmu, 0.01, start={"F_d": 2000.0, "adc_bits": bits})
    assert np.all(SENS * up["a_p"] > 10.0)
    assert np.all(up["acc_sensor"] == high)
    down = sim(fmu, 0.01, start={"F_d": -2000.0, "adc_bits": bits})
    assert np.all(down["acc_sensor"] == -10.0)


def test_accelerometer_noise(fmu):
    start = {"sensor_noise_rms": 0.01, "adc_bits": 0, "noise_seed": 7}
    a = sim(fmu, 4.0, start=start)["acc_sensor"]
    b = sim(fmu, 4.0, start=start)["acc_sensor"]
    c = sim(fmu, 4.0, start={**start, "noise_seed": 8})["acc_sensor"]
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.sqrt(np.mean(a**2)) == pytest.approx(0.01, rel=0.05)
    assert abs(np.mean(a)) < 4 * 0.01 / np.sqrt(len(a))
    assert abs(np.corrcoef(a[1:], a[:-1])[0, 1]) < 0.1  # white


# 10 -----------------------------------------------------------------------------------------


def test_validate_and_units(fmu):
    assert validate_fmu(fmu) == []
    md = read_model_description(fmu)
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.coSimulation.canGetAndSetFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    for name in OUTPUTS + ["V_valve", "x_base", "v_base", "a_base", "F_d"]:
        assert name in by_name, name
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit, v.name
    assert by_name["P_chamber"].start == str(P0) or float(by_name["P_chamber"].start) == P0
    assert by_name["acc_sensor"].unit == "V" and by_name["sensor_sensitivity"].unit == "V/(m/s2)"


def _slave(fmu, tmp_path, reals, log=None):
    """An initializing plant slave; `log` collects the FMU's log messages (loggingOn)."""
    md = read_model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(fmu, str(tmp_path / "unz")),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="plant",
    )
    if log is None:
        s.instantiate()
    else:
        def logger(env, instance, status, category, message):  # noqa: ANN001, ANN202
            log.append(message.decode())

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))  # formats the printf-style varargs
        s.instantiate(callbacks=callbacks, loggingOn=True)
        s._keep_callbacks = callbacks  # ctypes callbacks must outlive the instance
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    for name, value in reals.items():
        s.setReal([vr[name]], [value])
    return s, vr


def test_fmu_state_round_trip(fmu, tmp_path):
    s, vr = _slave(fmu, tmp_path, {"sensor_noise_rms": 0.02, "x_p0": 1e-4, "hyst_force": 3.0})
    s.exitInitializationMode()
    ins = [vr[n] for n in ("V_valve", "x_base", "v_base", "a_base", "F_d")]
    outs = [vr[n] for n in OUTPUTS]

    def run(t0, n):
        rows = []
        for k in range(n):
            t = t0 + k * 1e-3
            s.setReal(ins, [0.3 * math.sin(20 * t), 1e-5 * t, 1e-5, 0.0, 1.0])
            s.doStep(t, 1e-3)
            rows.append(s.getReal(outs))
        return rows

    run(0.0, 50)
    state = s.getFMUstate()
    first = run(0.05, 30)
    s.setFMUstate(state)
    assert run(0.05, 30) == first
    restored = s.deSerializeFMUstate(s.serializeFMUstate(state))
    s.setFMUstate(restored)
    assert run(0.05, 30) == first
    s.terminate()
    s.freeInstance()


def test_invalid_parameters_are_rejected(fmu, tmp_path):
    log: list[str] = []
    s, vr = _slave(fmu, tmp_path, {"m_p": -1.0}, log)
    with pytest.raises(FMICallException, match="fmi2ExitInitializationMode failed") as failed:
        s.exitInitializationMode()
    assert failed.value.status == fmi2Fatal  # pythonfmu reports an exception in the slave as fatal
    assert any("m_p=-1.0 must be > 0" in line for line in log), log
    with pytest.raises(ValueError, match="integrator=2"):
        pm.PlantModel({"integrator": 2, "nonlinear_chamber": True})
    with pytest.raises(ValueError, match="m_p"):
        pm.PlantModel({"m_p": float("nan")})


def test_non_finite_state_is_reported():
    model = pm.PlantModel()
    with pytest.raises(pm.PlantError, match="non-finite"):
        model.step(0.0, 1e-3, (0.0, 0.0, 0.0, 0.0, float("inf")))


# Hysteresis -----------------------------------------------------------------------------------


def test_dahl_hysteresis_monotonic_branch():
    """While the relative velocity keeps its sign, Dahl's F_h = Fc (1 - exp(-sigma |u| / Fc))."""
    Fc, sigma, vb = 4.0, 1e5, 0.01
    model = pm.PlantModel({"hyst_force": Fc, "hyst_stiffness": sigma, "k_d": 0.0, "c_d": 0.0})
    assert model.method == pm.RK4
    h = 1e-4
    checked = 0
    for k in range(400):
        t = k * h
        model.step(t, h, (0.0, vb * t, vb, 0.0, 0.0))
        te = t + h
        u = vb * te - model.x_p  # relative displacement base - payload (w = -(v_p - v_b) > 0)
        if vb - model.v_p <= 0:
            break
        Fh = model.F_diaphragm
        assert Fh == pytest.approx(Fc * (1 - math.exp(-sigma * u / Fc)), rel=1e-6, abs=1e-12)
        checked += 1
    assert checked > 100 and model.F_diaphragm > 0.9 * Fc


def test_tunable_parameter_and_runtime_error(fmu, tmp_path):
    s, vr = _slave(fmu, tmp_path, {"V_valve": 1.0})
    s.exitInitializationMode()
    t = 0.0
    for _ in range(100):
        s.doStep(t, 1e-3)
        t += 1e-3
    assert s.getReal([vr["mdot"]])[0] == pytest.approx(1e-4 * (1 - math.exp(-0.1 / 0.005)), rel=1e-9)
    s.setReal([vr["valve_K"]], [2e-4])  # tunable: takes effect at the next step
    for _ in range(100):
        s.doStep(t, 1e-3)
        t += 1e-3
    assert s.getReal([vr["mdot"]])[0] == pytest.approx(2e-4, rel=1e-6)
    s.setReal([vr["F_d"]], [float("nan")])
    with pytest.raises(FMICallException, match="fmi2DoStep failed") as failed:
        s.doStep(t, 1e-3)
    assert failed.value.status in (fmi2Error, fmi2Discard)
    s.terminate()
    s.freeInstance()
