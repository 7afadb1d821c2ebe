"""Tests of pvi_cosim/stability.py: Appendix A (continuous delay system) and the sampled TDC loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from pvi_cosim.analysis import stability as st

L = 1e-3
K_D, K_P = st.desired_gains(1.0, 22.0)
W_N = 2 * math.pi * 22.0
B = st.plant_B()
T2 = st.TABLE2_PLANT


def test_paper_constants() -> None:
    assert st.plant_M() == pytest.approx(8.892e-5, rel=1e-3)
    assert st.plant_M_prime() == pytest.approx(0.8892, rel=1e-3)
    assert B == pytest.approx(154.97, rel=1e-3)  # P0 = 3.51 bar gauge: 4.523 bar absolute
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
    assert r == pytest.approx(0.0642, abs=1e-4)  # the cruder L K_P / K_D = L w_n / 2 would be 0.0691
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


def test_nyquist_figure(tmp_path, monkeypatch) -> None:
    import matplotlib.image
    from matplotlib.figure import Figure

    saved: list[Figure] = []
    real = Figure.savefig
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: (saved.append(self), real(self, *a, **k))[1])
    path = st.nyquist_figure(tmp_path / "fig16.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = saved
    ratios = (0.5, 0.8, 1.3, 1.9, 2.0, 2.2)
    for ax, r in zip(fig.axes, ratios, strict=True):
        curve, _mirror, circle, minus_one = ax.get_lines()[:4]
        # the paper's condition (35): g(jw) ends on the circle of radius |1 - r| for high w, drawn dotted
        radius = np.hypot(circle.get_xdata(), circle.get_ydata())
        np.testing.assert_allclose(radius, abs(1 - r), rtol=1e-12)
        tail = np.hypot(curve.get_xdata()[-1000:], curve.get_ydata()[-1000:])
        np.testing.assert_allclose(tail, abs(1 - r), rtol=1e-3, atol=1e-6)
        assert (minus_one.get_xdata()[0], minus_one.get_ydata()[0]) == (-1, 0)
        # the gain margin of that circle, -20 log10 |1 - r| (inf never occurs in these ratios)
        # (+ 0.0: at r = 2 the margin is -0.0, printed 0.00, never "-0.00 dB")
        assert ax.get_title() == f"M̄ = {r:g} M   GM = {round(-20 * math.log10(abs(1 - r)), 2) + 0.0:.2f} dB"
        assert "-0.00" not in ax.get_title()
    image = matplotlib.image.imread(path)
    assert image.shape[:2] == (round(8 * 110), round(12 * 110)) and np.std(image[..., :3]) > 0.05


# ---------------------------------------------------------------------- independent sampled loop ----
# The sampled loop at L = 1 ms written out here from the paper, not from pvi_cosim.stability: plant
# eq. (7) with the valve lag (22), Table 2 numbers and no diaphragm, v' = a, a' = -B v + q/M,
# tau q' = -q + K V, held over each sample (ZOH, matrix exponential); the discrete TDC law of
# fmus/tdc_controller (Tustin velocity with the 0.1 Hz leak, backward-difference jerk, TDE
# Hhat = Vp_{k-1} - Mbar jerk_k, u = Mbar (-2 zeta w_n a - w_n^2 v), valve inversion with tau/L).
AP, MP, VT, P0, RG, TG, NP = 2.518e-3, 87.0, 2.978e-4, 3.51e5 + 1.01325e5, 286.9, 288.1, 1.4  # P0: 3.51 bar gauge
B_HAND = AP / MP * NP * AP * P0 / VT
M_HAND = MP * VT / (AP * NP * RG * TG)
K_V, TAU_V, LEAK_HZ = 1e-4, 0.005, 0.1


def hand_loop_radius(mbar_p: float, zeta: float = 1.0, f_n: float = 22.0, h: float = 1e-3) -> float:
    """Largest |z| of the loop's transition matrix, without the accelerometer-invisible drift at z = 1."""
    cont = np.zeros((4, 4))
    cont[:3, :3] = [[0.0, 1.0, 0.0], [-B_HAND, 0.0, 1.0 / M_HAND], [0.0, 0.0, -1.0 / TAU_V]]
    cont[2, 3] = K_V / TAU_V
    e = expm(cont * h)
    w = 2 * math.pi * f_n
    half = math.pi * LEAK_HZ * h

    def step(z: np.ndarray) -> np.ndarray:  # z = [v, a, q, a_prev, v_est_prev, vp_prev]
        a = z[1]
        v_est = ((1 - half) * z[4] + 0.5 * h * (a + z[3])) / (1 + half)
        vp = z[5] - mbar_p * (a - z[3]) / h + mbar_p * (-2 * zeta * w * a - w * w * v_est)
        volts = vp + TAU_V / h * (vp - z[5])
        return np.concatenate([e[:3, :3] @ z[:3] + e[:3, 3] * volts, [a, v_est, vp]])

    phi = np.column_stack([step(col) for col in np.eye(6)])
    z = np.linalg.eigvals(phi)
    drift = int(np.argmin(np.abs(z - 1.0)))
    assert abs(z[drift] - 1.0) < 1e-9  # the drift mode is there for every gain
    return float(np.max(np.abs(np.delete(z, drift))))


def hand_crossing(lo: float, hi: float) -> float:
    """The M-bar' in [lo, hi] where the hand loop's spectral radius crosses 1 (bisection)."""
    inside = hand_loop_radius(lo) < 1.0
    assert (hand_loop_radius(hi) < 1.0) != inside
    while hi / lo - 1 > 1e-8:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if (hand_loop_radius(mid) < 1.0) == inside else (lo, mid)
    return lo


def test_stable_range_at_1ms_is_the_hand_loops() -> None:
    Mp = M_HAND / K_V
    low, high = st.stability_range(T2)
    # Both bisect, to 1e-6 (stability_range) and 1e-8 (here): the ends agree to that, measured 1.9e-7.
    assert low == pytest.approx(hand_crossing(0.05 * Mp, 0.09 * Mp), rel=2e-6)
    assert high == pytest.approx(hand_crossing(1.3 * Mp, 1.6 * Mp), rel=2e-6)
    assert hand_loop_radius(0.04) > 1.0  # the paper's M-bar' = 0.04 is outside (unstable)


@pytest.mark.parametrize("zeta", [0.7, 1.5])
def test_spectral_radius_is_the_hand_loops_at_other_damping(zeta: float) -> None:
    # Away from zeta = 1, where 2 zeta w_n and 2 zeta^2 w_n differ; the same eigenvalues up to rounding.
    Mp = M_HAND / K_V
    for ratio in (0.1, 0.5, 1.0, 1.4):
        assert st.spectral_radius(ratio * Mp, T2, {"zeta": zeta}) == pytest.approx(
            hand_loop_radius(ratio * Mp, zeta=zeta), rel=1e-12)  # measured 2.3e-15: eigenvalue rounding
