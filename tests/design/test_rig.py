"""The realistic rig (issue #17): sensor chain, converter, orifice valve, levelling, against analytic
cases; the shipped scenarios carry pvi_cosim.design.rig's values. Short runs only."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal as sp_signal

from pvi_cosim.design import levelling, rig
from pvi_cosim.design.loops import make_law, run_loop
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain.physics import plant_module

ROOT = Path(__file__).resolve().parents[2]
H = 1e-3


def _plant(**params: float):  # noqa: ANN202 - a PlantModel
    return plant_module().PlantModel(params)


def test_noise_psd_level_matches_the_specified_density() -> None:
    # At rest the sensor output is the noise alone; its one-sided PSD must be the specified level
    # when the step is 1/(2 bandwidth). 60 s, Welch with 1 s Hann segments (119 averages): the mean
    # over 10-400 Hz (391 bins) has a relative standard error of ~0.5 %; 3 % is six of those.
    psd = 1e-14
    plant = _plant(sensor_noise_psd=psd, noise_bandwidth=0.5 / H, adc_bits=0, noise_seed=3)
    plant.reset()
    y = np.empty(60_000)
    for k in range(y.size):
        plant.step(k * H, H, (0.0, 0.0, 0.0, 0.0, 0.0))
        y[k] = plant.acc_sensor
    f, p = sp_signal.welch(y, fs=1 / H, nperseg=1000)
    band = (f >= 10) & (f <= 400)
    assert np.mean(p[band]) == pytest.approx(psd, rel=0.03)


def test_converter_code_step_is_lsb_over_the_gain() -> None:
    # 16 bits over +-10 V behind a x100 gain, read back in sensor volts: steps of 20/65536/100 V.
    plant = _plant(conditioning_gain=100.0)
    lsb = 20.0 / 2**16 / 100.0
    a = np.linspace(-3e-5, 3e-5, 4001)  # m/s2, about +-10 codes
    y = np.array([plant._sensor(float(x), 0.0) for x in a])
    codes = y / lsb
    assert np.max(np.abs(codes - np.round(codes))) < 1e-9
    assert set(np.round(np.diff(np.unique(codes)), 9)) == {1.0}
    # round to nearest: the reading is within half a code of the input
    assert np.max(np.abs(y - plant.sens * a)) <= 0.5 * lsb * (1 + 1e-9)
    # clipping at the converter's range, referred back: +-10 V / 100
    assert plant._sensor(1.0, 0.0) == pytest.approx(10.0 / 100.0 - lsb)


def test_iepe_high_pass_decays_a_held_acceleration() -> None:
    # First-order high-pass s/(s + w): a constant input decays as exp(-w t). Tustin at wh = 1e-3:
    # relative error ~(wh)^2/12 per step, < 1e-5 over the record.
    fc = 0.159
    plant = _plant(sensor_hp_hz=fc, adc_bits=0)
    a0 = 0.01
    y0 = plant._sensor(a0, 0.0)
    ys = [plant._sensor(a0, H) for _ in range(2000)]
    t = H * np.arange(1, 2001)
    assert np.allclose(np.array(ys) / y0, np.exp(-2 * math.pi * fc * t), rtol=1e-4, atol=1e-6)


def test_table_top_mode_gain_at_dc_and_at_resonance() -> None:
    # Base-excited resonator (2 zeta w s + w^2)/(s^2 + 2 zeta w s + w^2): gain 1 at DC and
    # sqrt(1 + 4 zeta^2)/(2 zeta) at w; the Tustin map is prewarped at w, so exact there.
    f0, zeta = 50.0, 0.05
    plant = _plant(mode_hz=f0, mode_zeta=zeta, adc_bits=0, sensor_sensitivity=1.0)
    plant._sensor(0.0, 0.0)
    t = H * np.arange(1, 8001)
    y = np.array([plant._sensor(math.sin(2 * math.pi * f0 * tk), H) for tk in t])
    steady = y[t > 4.0]
    expected = math.sqrt(1 + 4 * zeta**2) / (2 * zeta)
    assert np.max(np.abs(steady)) == pytest.approx(expected, rel=0.01)  # sampled peak of a 20-sample sine
    dc = _plant(mode_hz=f0, mode_zeta=zeta, adc_bits=0, sensor_sensitivity=1.0)
    dc._sensor(0.0, 0.0)
    assert [dc._sensor(1.0, H) for _ in range(4000)][-1] == pytest.approx(1.0, abs=1e-9)


def test_orifice_valve_flow_law() -> None:
    b = 0.528
    # P0 = 3.51 bar abs here (the default is 4.523, docs/plant.md): both directions choked at P0
    # (3.51/7 and 1/3.51 below b), flow ~ upstream pressure.
    plant = _plant(valve_model=1, supply_pressure=7.0e5, exhaust_pressure=1.0e5, critical_ratio=b, P0=3.51e5)
    P0, K = plant.P0, plant.K
    fill, vent = plant.orifice_flow(1.0, P0), plant.orifice_flow(-1.0, P0)
    assert fill / -vent == pytest.approx(7.0e5 / P0)
    assert (fill - vent) / 2 == pytest.approx(K)  # mean gain at P0 = the paper's K
    # Subsonic above b: P_up sqrt(1 - ((r - b)/(1 - b))^2), r = P_down/P_up.
    r = 5.0e5 / 7.0e5
    expected = K * 7.0e5 * math.sqrt(1 - ((r - b) / (1 - b)) ** 2) / plant.g0
    assert plant.orifice_flow(1.0, 5.0e5) == pytest.approx(expected)
    assert plant.orifice_flow(1.0, 7.0e5) == 0.0 and plant.orifice_flow(-1.0, 1.0e5) == 0.0
    # The valve lag settles on the orifice flow at the chamber's pressure (valve lag 5 ms, 0.2 s).
    plant.reset()
    for k in range(200):
        plant.step(k * H, H, (0.5, 0.0, 0.0, 0.0, 0.0))
    assert plant.mdot == pytest.approx(plant.orifice_flow(0.5, plant.P_chamber), rel=1e-3)


def test_levelling_law_on_an_integrator_is_first_order() -> None:
    # x' = g V with V = -kp x (filter far above the loop): x = x0 exp(-g kp t) up to the sampling,
    # (1 - g kp L)^k against exp(-g kp k L): relative error ~ k (g kp L)^2 / 2 = 2.5e-3 at 5 time constants.
    g, kp = 2e-3, 1.0e3  # m/(V s), V/m: time constant 0.5 s
    law = make_law("levelling", {"kp": kp, "f_filter": 1e4, "v_limit": 100.0})
    x, xs = 1e-3, []
    for _ in range(2500):
        x += g * law.sample(x, H) * H
        xs.append(x)
    t = H * np.arange(1, 2501)
    assert np.allclose(np.array(xs) / 1e-3, np.exp(-g * kp * t), rtol=3e-3, atol=1e-4)


def test_levelling_design_meets_its_crossover_and_returns_the_height() -> None:
    tdc = {"Mbar_p": 0.04, "f_n": 3.50141, "zeta": 1.0}
    inner = levelling.tdc_inner(tdc)
    gains = levelling.design(inner, 0.05)
    m = levelling.loop_margins(inner, gains)
    assert m["crossover_hz"] == pytest.approx(0.05, rel=0.01)
    assert m["phase_margin_deg"] > 60 and m["bandwidth_hz"] < 0.1
    # In the sampled TDC loop: a 1 mm initial height offset (closed-loop bandwidth 0.06 Hz) is gone
    # after 40 s; without levelling TDC leaves it (it sees accelerations only).
    lev = make_law("levelling", rig.levelling_params("tdc", tdc))
    with_lev = run_loop(make_law("tdc", tdc), {"x_p0": 1e-3}, H, n_steps=40_000, levelling=lev)
    without = run_loop(make_law("tdc", tdc), {"x_p0": 1e-3}, H, n_steps=40_000)
    assert abs(with_lev["x_p"][-1]) < 0.05e-3
    assert abs(without["x_p"][-1]) > 0.5e-3


@pytest.mark.parametrize("name", ["hammer", "seismic", "combined"])
def test_shipped_scenarios_are_the_realistic_rig(name: str) -> None:
    sc = Scenario.load(ROOT / "scenarios" / f"{name}.yaml")
    for case in sc.cases:
        plant = sc.system(case).component("plant").parameters
        for key, value in rig.plant_params(name).items():
            assert plant[key] == pytest.approx(value), (case, key)
        assert plant.get("adc_bits", 16) == 16 and plant["sensor_noise_psd"] > 0 and plant["adc_noise_rms"] > 0


@pytest.mark.parametrize("name", ["hammer", "seismic", "combined"])
def test_idealised_overrides_restore_the_rig_of_before(name: str) -> None:
    sc = Scenario.load(ROOT / "scenarios" / f"{name}.yaml", rig.idealised_overrides(name))
    for case in sc.cases:
        system = sc.system(case)
        plant = system.component("plant").parameters
        assert plant["sensor_noise_psd"] == 0 and plant["adc_noise_rms"] == 0 and plant["sensor_hp_hz"] == 0
        assert plant["conditioning_gain"] == 1 and plant["adc_bits"] == (16 if name == "hammer" else 0)
        assert system.component("levelling").parameters["enabled"] is False


def test_tde_error_of_the_noise_calibration_grows_with_the_converter_noise() -> None:
    # 5 s of the seismic tdc case: the TDE error is the idealised 0.006 plus a part that grows with
    # the noise referred to the payload; the fitted 5.34e-4 V gives 0.031 over 260 s (docs/calibration.md).
    from pvi_cosim.design import noise_calibration as nc

    base = rig.plant_params("seismic")
    ratios = [nc.tde_ratio(nc.seismic_tdc({**base, "adc_noise_rms": n}, stop=5.0))[0] for n in (0.0, 5.34e-4, 2e-3)]
    assert ratios[0] < ratios[1] < ratios[2]
    assert 0.02 < ratios[1] < 0.045
