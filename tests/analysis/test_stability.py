"""Tests of pvi_cosim/stability.py: Appendix A (continuous delay system) and the sampled TDC loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pvi_cosim.analysis import stability as st

L = 1e-3
K_D, K_P = st.desired_gains(1.0, 22.0)
W_N = 2 * math.pi * 22.0
B = st.plant_B()
T2 = st.TABLE2_PLANT


def test_paper_constants() -> None:
    assert st.plant_M() == pytest.approx(8.892e-5, rel=1e-3)
    assert st.plant_M_prime() == pytest.approx(0.8892, rel=1e-3)
    assert B == pytest.approx(120.25, rel=1e-3)
    assert K_D == pytest.approx(276.46, rel=1e-4) and K_P == pytest.approx(19107.6, rel=1e-4)


@pytest.mark.parametrize("r", [0.045, 0.5, 0.8, 1.3, 1.9, 2.2])
def test_g_tends_to_circle_of_radius_1_minus_r(r: float) -> None:
    omega = np.linspace(1e6, 1e6 + 2 * np.pi / L, 500)
    g = st.g_of_jw(omega, r, L, K_D, K_P, B)
    assert np.allclose(np.abs(g), abs(1 - r), rtol=1e-3, atol=1e-6)
    # and it is -(1 - r) e^{-jwL}: the whole circle is swept once per 2 pi / L
    assert np.allclose(g, -(1 - r) * np.exp(-1j * omega * L), rtol=0, atol=2e-3)


def test_g_at_zero_frequency() -> None:
    assert st.g_of_jw(0.0, 0.5, L, K_D, K_P, B) == pytest.approx(-B / (0.5 * K_P + B))


def test_gain_margin() -> None:
    assert st.gain_margin_db(0.5) == pytest.approx(20 * math.log10(2))
    assert st.gain_margin_db(1.5) == pytest.approx(20 * math.log10(2))
    assert st.gain_margin_db(0.8) == pytest.approx(13.979, abs=1e-3)
    assert st.gain_margin_db(1.9) == pytest.approx(0.915, abs=1e-3)
    assert st.gain_margin_db(2.0) == pytest.approx(0.0, abs=1e-12)
    assert st.gain_margin_db(2.2) == pytest.approx(-1.584, abs=1e-3)
    assert st.gain_margin_db(1.0) == math.inf
    assert st.gain_margin_db(0.045) == pytest.approx(0.40, abs=0.01)  # positive, yet unstable: below


@pytest.mark.parametrize("Lc", [1e-4, 1e-3])
@pytest.mark.parametrize("r", [0.003, 0.006, 0.03, 0.045, 0.06, 0.08, 0.5, 1.0, 1.9])
def test_nyquist_matches_pade_roots(Lc: float, r: float) -> None:
    """Number of RHP roots: Nyquist winding vs numpy.roots of the (3,3) Padé polynomial."""
    roots = st.quasi_polynomial_pade_roots(r, Lc, K_D, K_P, B, order=3)
    pade_rhp = int(np.sum(roots.real > 0))
    assert st.nyquist_encircles_minus_one(r, Lc, K_D, K_P, B) == pade_rhp
    assert st.continuous_delay_stable(r, Lc, K_D, K_P, B) == (pade_rhp == 0)


def test_nyquist_outside_paper_condition() -> None:
    assert st.nyquist_encircles_minus_one(2.2, L, K_D, K_P, B) == math.inf
    assert not st.continuous_delay_stable(2.0, L, K_D, K_P, B)
    # The paper's tuned ratio: positive gain margin but two RHP roots (~17 Hz)
    assert st.nyquist_encircles_minus_one(0.045, L, K_D, K_P, B) == 2


def test_routh_bound() -> None:
    r = st.routh_bound(L, 1.0, W_N, B)
    assert r == pytest.approx(L * (K_P - B) / (K_D + L * K_P))
    assert r == pytest.approx(0.0642, abs=1e-4)
    assert L * W_N / 2 == pytest.approx(0.0691, abs=1e-4)  # the cruder L K_P / K_D
    # the 3rd-order polynomial is marginal exactly there
    poly = [L * (1 - r), r, r * K_D + L * B, r * K_P]
    assert np.max(np.roots(poly).real) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("Lc", [1e-4, 2e-4])
def test_routh_bound_matches_discrete_and_continuous_for_small_L(Lc: float) -> None:
    r = st.routh_bound(Lc, 1.0, W_N, B)
    low, _ = st.stability_range(T2, None, Lc)
    assert low / st.plant_M_prime(T2) == pytest.approx(r, rel=0.03)
    assert st.continuous_delay_stable(1.03 * r, Lc, K_D, K_P, B)
    assert not st.continuous_delay_stable(0.97 * r, Lc, K_D, K_P, B)


def test_discrete_matrix_reproduces_time_simulation() -> None:
    """Φ applied to the loop state equals PlantModel + TdcLaw step by step (linear settings)."""
    m = 0.3
    phi = st.discrete_loop_matrix(m, T2, None, L)
    sim = st.simulate_loop(m, T2, None, L, duration=0.05, x_p0=1e-4)
    plant = st.PlantModel({**T2, "x_p0": 1e-4, "adc_bits": 0, "adc_range": 1e300})
    a0 = plant.a_p
    # law start: a_{-1} = a_0, v_{-1} = 0, Vp_{-1} = 0
    z = np.array([plant.v_p, a0, plant.mdot, a0, 0.0, 0.0])
    for k in range(len(sim.a_p)):
        assert z[1] == pytest.approx(sim.a_p[k], rel=1e-8, abs=1e-12 * abs(a0))
        z = phi @ z


def test_drift_mode_is_removed_exactly() -> None:
    phi = st.discrete_loop_matrix(0.5, None, None, L)
    w = st.drift_mode(phi)
    assert w is not None and w[1] == 0.0  # a_p = 0 on that mode
    assert np.allclose(phi @ w, w, atol=1e-12)
    full = np.sort(np.abs(st.discrete_loop_poles(0.5, None, None, L, include_drift=True)))
    red = np.sort(np.abs(st.discrete_loop_poles(0.5, None, None, L)))
    assert len(red) == len(full) - 1
    assert full[-1] == pytest.approx(1.0, abs=1e-9) and red[-1] < 0.95


@pytest.mark.parametrize(
    "plant,law,Lc",
    [
        (T2, None, 1e-3),
        (None, None, 1e-3),  # PlantModel DEFAULTS (k_d, c_d as they are now)
        (T2, {"jerk_delay": 1}, 1e-3),
        (T2, None, 1e-4),
    ],
)
def test_discrete_poles_agree_with_simulation_at_both_ends(plant, law, Lc) -> None:
    low, high = st.stability_range(plant, law, Lc, rel_tol=1e-4)
    for m, expect in ((0.93 * low, False), (1.07 * low, True), (0.95 * high, True), (1.05 * high, False)):
        assert (st.spectral_radius(m, plant, law, Lc) < 1) == expect
        assert st.simulate_loop(m, plant, law, Lc, linear=True).stable == expect, (m, expect)


def test_paper_gains_unstable_on_table2_plant() -> None:
    """M̄' = 0.04 oscillates at ~17-19 Hz into the ±10 V limit; 0.06 M' and above settle."""
    assert st.spectral_radius(0.04, T2) > 1.005
    assert 15.0 < st.dominant_pole_frequency(0.04, T2) < 20.0
    full = st.simulate_loop(0.04, T2, None, L, linear=False)
    assert not full.stable and full.sat_fraction > 0.15
    assert st.simulate_loop(0.08, T2, None, L, linear=False).stable
    low, high = st.stability_range(T2)
    Mp = st.plant_M_prime(T2)
    assert 0.066 < low / Mp < 0.069 and 1.43 < high / Mp < 1.46


def test_full_loop_confirms_ends_at_1ms() -> None:
    rep = st.confirm_range(T2, None, 1e-3, margin=0.05)
    assert rep.linear_ok and rep.full_ok


def test_interpretations_that_make_0p04_stable() -> None:
    assert st.spectral_radius(0.04, T2, {"f_n": 22.0 / (2 * math.pi)}) < 1  # f_n in rad/s
    assert st.spectral_radius(0.04, T2, None, 5e-4) < 1  # L = 0.5 ms
    assert st.spectral_radius(0.04, {**T2, "valve_K": 1.6e-4}) < 1  # M' = 0.556
    assert st.spectral_radius(0.04, T2, {"zeta": 1.7}) < 1


def test_no_valve_inversion_never_stable_at_1ms() -> None:
    assert st.stable_intervals(T2, {"valve_inversion": False}, 1e-3) == []
    assert all(math.isnan(x) for x in st.stability_range(T2, {"valve_inversion": False}, 1e-3))


def test_nyquist_figure(tmp_path) -> None:
    path = st.nyquist_figure(tmp_path / "fig16.png")
    assert path.stat().st_size > 10_000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
