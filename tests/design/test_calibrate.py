"""Calibration of the passive diaphragm (pvi_cosim/calibrate.py, docs/calibration.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvi_cosim.design import calibrate as cal

pm = cal.plant_module()
KD, CD = float(pm.DEFAULTS["k_d"]), float(pm.DEFAULTS["c_d"])

#: What passive_figures gives for the calibrated defaults (k_d = 23080 N/m, c_d = 89 N s/m),
#: seed 1, measured when the defaults were set (docs/calibration.md, results table).
FIT = {
    "transmissibility_peak": 9.8114,
    "transmissibility_rms_1_10hz": 2.6104,
    "transmissibility_rms_10_30hz": 0.04737,
    "settling_time_2pct_s": 3.1618,
}
#: The remaining disagreement with the paper (figure / paper - 1) that the 2-parameter fit
#: achieves: a single lightly damped Kelvin-Voigt mode cannot hit both band RMS values (see
#: docs/calibration.md). Asserted to within 0.2 percentage points, not loosened.
GAP = {
    "transmissibility_peak": -0.0030,
    "transmissibility_rms_1_10hz": -0.0791,
    "transmissibility_rms_10_30hz": +0.0645,
    "settling_time_2pct_s": +0.0199,
}


@pytest.fixture(scope="module")
def figures() -> dict[str, float]:
    return cal.passive_figures(KD, CD)


def test_defaults_are_the_calibrated_values():
    assert (KD, CD) == (23080.0, 89.0)
    assert pm.DEFAULTS["hyst_force"] == 0.0  # hysteresis stays off: the fit does not use it


def test_defaults_reproduce_the_fit(figures):
    for name, value in FIT.items():
        assert figures[name] == pytest.approx(value, rel=1e-3), name
    assert figures["transmissibility_peak_freq"] == pytest.approx(3.2)


def test_gap_to_the_paper_is_as_documented(figures):
    for name, gap in GAP.items():
        err = figures[name] / cal.PAPER[name] - 1.0
        assert abs(err - gap) < 0.002, f"{name}: {err:+.4f} vs documented {gap:+.4f}"
    # In words: peak within 0.5 %, settling within 2.5 %, the two band RMS within 8 %.
    assert abs(figures["transmissibility_peak"] / cal.PAPER["transmissibility_peak"] - 1) < 0.005
    assert abs(figures["settling_time_2pct_s"] / cal.PAPER["settling_time_2pct_s"] - 1) < 0.025
    assert abs(figures["transmissibility_rms_1_10hz"] / cal.PAPER["transmissibility_rms_1_10hz"] - 1) < 0.08
    assert abs(figures["transmissibility_rms_10_30hz"] / cal.PAPER["transmissibility_rms_10_30hz"] - 1) < 0.07


def test_objective_increases_away_from_the_fit():
    f0 = cal.objective(KD, CD)
    assert f0 == pytest.approx(0.01108, rel=0.01)
    for a, b in ((1.1, 1.0), (0.9, 1.0), (1.0, 1.1), (1.0, 0.9)):
        assert cal.objective(KD * a, CD * b) > f0 * 1.05, (a, b)


@pytest.mark.parametrize("kd, cd", [(KD, CD), (30000.0, 200.0)])
def test_fast_simulator_matches_plant_model(kd, cd):
    """Seismic base motion and a hammer blow together, 3 s on the 1 ms grid, exact PlantModel."""
    t, x, v, a = cal.seismic_signals(1)
    n = 3000
    x, v, a = x[: n + 1], v[: n + 1], a[: n + 1]
    force = cal.signals.Hammer(-200.0, 0.008, [1.0]).force(t[: n + 1])
    fast = cal.PassiveSimulator({"k_d": kd, "c_d": cd}).payload_acceleration(force, x, v, a)
    model = pm.PlantModel({"k_d": kd, "c_d": cd, "adc_bits": 0, "integrator": pm.EXACT})
    ref = [model.a_p]
    for k in range(n):
        model.step(k * 1e-3, 1e-3, (0.0, x[k], v[k], a[k], force[k]))
        ref.append(model.a_p)
    ref = np.array(ref)
    assert np.max(np.abs(fast - ref)) < 1e-9 * np.max(np.abs(ref))
    # RK4 (what a nonlinear configuration would use) agrees too.
    rk = pm.PlantModel({"k_d": kd, "c_d": cd, "adc_bits": 0, "integrator": pm.RK4})
    ref4 = [rk.a_p]
    for k in range(n):
        rk.step(k * 1e-3, 1e-3, (0.0, x[k], v[k], a[k], force[k]))
        ref4.append(rk.a_p)
    assert np.max(np.abs(fast - np.array(ref4))) < 1e-6 * np.max(np.abs(ref))


def test_hammer_blow_definition():
    t, force = cal.hammer_signals()
    assert t[-1] == pytest.approx(8.0)
    impulse = float(np.sum(force) * cal.STEP)
    assert impulse == pytest.approx(-200.0 * 2 * 0.008 / math.pi, rel=1e-12)  # -1.0186 N s
    assert np.flatnonzero(force)[[0, -1]].tolist() == [1000, 1007]  # 8 steps from t = 1 s


def test_settling_band_is_two_percent_of_the_blow_peak(figures):
    # The peak |a_p| is reached during the blow (F/m ~ 2.3 m/s2), so the band is 0.045 m/s2.
    assert figures["peak_response"] == pytest.approx(2.2306, rel=1e-3)


def test_seed_dependence_of_the_estimator():
    f2 = cal.passive_figures(KD, CD, seed=2)
    # The 10-30 Hz RMS hardly depends on the excitation; the bin-limited peak does (docs).
    assert f2["transmissibility_rms_10_30hz"] == pytest.approx(FIT["transmissibility_rms_10_30hz"], rel=0.01)
    assert f2["transmissibility_peak"] > 1.1 * FIT["transmissibility_peak"]


def test_calibrate_api_short_run():
    res = cal.calibrate((26000.0, 90.0), maxiter=4)
    assert isinstance(res, cal.CalibrationResult)
    assert res.cost <= cal.objective(26000.0, 90.0)
    assert set(res.figures) >= set(cal.PAPER)
    assert "transmissibility_peak" in res.table()
    assert res.natural_frequency == pytest.approx(math.sqrt((13482.34 + res.k_d) / 87) / (2 * math.pi), rel=1e-4)


def test_calibrate_returns_a_point_it_evaluated(monkeypatch):
    """The fit's result is a point the objective saw, with the cost it gave there, and the start is
    evaluated exactly. The objective here is 0 at the start (26000, 80) and 1 everywhere else: the old
    code evaluated exp(log(start)), which for these two values misses the start by 2-8 ulps whichever
    way a faithful log rounds (checked with 60-digit decimals), so it never found the 0, on any CPU."""
    start = (26000.0, 80.0)
    seen: list[tuple[float, float]] = []

    def fake(kd: float, cd: float, **_: object) -> float:
        seen.append((kd, cd))
        return 0.0 if (kd, cd) == start else 1.0 + abs(kd - start[0]) / start[0] + abs(cd - start[1]) / start[1]

    monkeypatch.setattr(cal, "objective", fake)
    monkeypatch.setattr(cal, "passive_figures", lambda kd, cd, **_: dict.fromkeys(cal.PAPER, 1.0))
    res = cal.calibrate(start, maxiter=6)
    assert seen[0] == start
    assert (res.k_d, res.c_d) == start and res.cost == 0.0
    assert (res.k_d, res.c_d, res.cost) in res.history
