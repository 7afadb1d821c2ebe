"""Stability of the TDC loop: the paper's Appendix A (continuous delay system) and the real sampled loop.

Two models are analysed (see docs/stability.md):

1. The paper's continuous-time delay system, eqs. (32)-(35): plant (8) ``M v̈ + M B v = ρQ`` in
   closed loop with TDC (20) where ``ρQ_{t-L}`` and ``v̈_{t-L}`` are exact delayed signals. Its
   characteristic equation is ``1 + g(s) = 0`` with ``g`` of eq. (34) (`g_of_jw`), studied with the
   Nyquist criterion (`nyquist_encircles_minus_one`, `continuous_delay_stable`). The paper's
   condition (35), ``|1 - M̄/M| < 1``, is the high-frequency limit of that Nyquist plot only.
2. The sampled loop as simulated by this project (`discrete_loop_matrix`, `discrete_loop_poles`):
   the linear `PlantModel` (payload, diaphragm k_d/c_d, linear chamber, valve lag, accelerometer
   gain) discretized exactly with a zero-order hold on V_valve over the sample period L, in feedback
   with the discrete `TdcLaw` equations written as a linear state space. `stability_range` finds
   where its spectral radius crosses 1 and `simulate_loop` checks the result with a plain-Python
   time simulation of `PlantModel` + `TdcLaw` (linear, or with the ADC and valve saturation).

Units: M̄' (``mbar_p``) in V/(m/s³); ``mbar_over_m`` = M̄/M = M̄'/M' dimensionless; L, τ in s;
ω, ω_n, K_D in rad/s (1/s); K_P and B in 1/s²; f_n in Hz.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm

from pvi_cosim.core.atomic import save_figure
from pvi_cosim.toolchain.physics import plant_module, tdc_module

_plant_mod = plant_module()
_law_mod = tdc_module()
PlantModel = _plant_mod.PlantModel
TdcLaw = _law_mod.TdcLaw
TdcParams = _law_mod.TdcParams

#: The ideal plant of the paper's eq. (8): Table 2 values, no diaphragm (k_d = c_d = 0).
TABLE2_PLANT: dict[str, float] = {"k_d": 0.0, "c_d": 0.0}


def plant_defaults() -> dict[str, Any]:
    """A fresh copy of `PlantModel` DEFAULTS (read at call time; k_d, c_d may be re-calibrated)."""
    return dict(_plant_mod.DEFAULTS)


# ---------------------------------------------------------------------------------------------
# Paper quantities


def plant_M(plant_params: dict | None = None) -> float:
    """M = ((A_p/m_p)(nRT/V_t))^-1 of eq. (10) [kg/s per m/s³]."""
    p = plant_defaults()
    p.update(plant_params or {})
    return p["m_p"] * p["V_t"] / (p["A_p"] * p["n_poly"] * p["R_gas"] * p["T_gas"])


def plant_M_prime(plant_params: dict | None = None) -> float:
    """M' = M/K [V/(m/s³)]: the M̄' at which M̄ = M (K = valve_K, kg/s per V)."""
    p = plant_defaults()
    p.update(plant_params or {})
    return plant_M(p) / p["valve_K"]


def plant_B(plant_params: dict | None = None) -> float:
    """B = (A_p/m_p)(n A_p P0/V_t) of Appendix A [1/s²] (pneumatic stiffness per payload mass)."""
    p = plant_defaults()
    p.update(plant_params or {})
    return p["A_p"] / p["m_p"] * p["n_poly"] * p["A_p"] * p["P0"] / p["V_t"]


def desired_gains(zeta: float, f_n: float) -> tuple[float, float]:
    """(K_D, K_P) = (2 ζ ω_n, ω_n²) with ω_n = 2π f_n; f_n in Hz, K_D in 1/s, K_P in 1/s²."""
    w_n = 2.0 * math.pi * f_n
    return 2.0 * zeta * w_n, w_n * w_n


# ---------------------------------------------------------------------------------------------
# Continuous delay system of Appendix A


def g_of_jw(omega: np.ndarray | float, mbar_over_m: float, L: float, K_D: float, K_P: float, B: float) -> np.ndarray:
    """g(jω) of eq. (34): -[(1 - r) s² + B] e^{-Ls} / [s² + r K_D s + (r K_P + B)], s = jω, r = M̄/M.

    omega in rad/s, L in s, K_D in 1/s, K_P and B in 1/s². The characteristic equation (33) is
    1 + g(s) = 0. As ω → ∞, g(jω) → -(1 - r) e^{-jωL}: a circle of radius |1 - r|.
    """
    s = 1j * np.asarray(omega, dtype=float)
    r = mbar_over_m
    num = -((1.0 - r) * s * s + B) * np.exp(-L * s)
    den = s * s + r * K_D * s + (r * K_P + B)
    return num / den


def gain_margin_db(mbar_over_m: float | np.ndarray) -> float | np.ndarray:
    """The paper's gain margin -20 log10 |1 - M̄/M| [dB] (infinite at M̄ = M)."""
    with np.errstate(divide="ignore"):
        return -20.0 * np.log10(np.abs(1.0 - np.asarray(mbar_over_m, dtype=float)))


def nyquist_encircles_minus_one(
    mbar_over_m: float, L: float, K_D: float, K_P: float, B: float, max_points: int = 4_000_000
) -> float:
    """Clockwise encirclements of -1 by g(jω), ω from -∞ to ∞ = number of right-half-plane roots of
    the quasi-polynomial D(s) - N(s) e^{-Ls} of eq. (33) (D has none for r = M̄/M > 0, B ≥ 0).

    Returns ``math.inf`` when |1 - r| ≥ 1 (the high-frequency circle of radius |1 - r| then winds
    around -1 once per 2π/L: a neutral delay system with infinitely many roots with Re s ≥ 0).

    Numerics: the Nyquist contour is closed by the arc |s| = W in the right half plane, with W chosen
    so that |N(s)/D(s)| < 1 on that arc; since |e^{-Ls}| ≤ 1 there, 1 + g stays in Re > 0 on the arc
    and adds exactly the principal-value phase difference. The phase along [0, W] is unwrapped on a
    grid refined until no step exceeds π/8 (symmetry gives the negative half). Units as `g_of_jw`.
    """
    r = mbar_over_m
    if not r > 0.0:
        raise ValueError("mbar_over_m must be > 0 (the denominator of g then has no RHP roots)")
    if abs(1.0 - r) >= 1.0:
        return math.inf
    # Radius W of the closing arc: sup over the RHP arc of |N/D| < 1 (checked on a grid).
    W = 10.0 * max(math.sqrt(abs(r * K_P + B)), r * K_D, 1.0 / L)
    theta = np.linspace(-np.pi / 2, np.pi / 2, 721)
    for _ in range(60):
        s = W * np.exp(1j * theta)
        nd = np.abs(((1.0 - r) * s * s + B) / (s * s + r * K_D * s + (r * K_P + B)))
        if nd.max() < 1.0 - 0.25 * (1.0 - abs(1.0 - r)):
            break
        W *= 2.0
    else:
        raise RuntimeError("could not close the Nyquist contour")
    n = max(20_000, int(64 * W * L / (2 * np.pi)) + 1)
    while True:
        # Dense near the plant/target resonance, linear over the delay circles.
        omega = np.unique(np.concatenate([np.linspace(0.0, W, n), np.geomspace(1e-3, W, 4000)]))
        phase = np.unwrap(np.angle(1.0 + g_of_jw(omega, r, L, K_D, K_P, B)))
        if np.max(np.abs(np.diff(phase))) < np.pi / 8 or n >= max_points:
            break
        n *= 4
    total = phase[-1] - phase[0]  # phase[0] = 0: 1 + g(0) = r K_P/(r K_P + B) > 0
    principal = math.atan2(math.sin(phase[-1]), math.cos(phase[-1]))
    # Counter-clockwise change along the closed contour = 2 (total - principal); Z = -that / 2π.
    return float(round(-2.0 * (total - principal) / (2.0 * np.pi)))


def continuous_delay_stable(mbar_over_m: float, L: float, K_D: float, K_P: float, B: float) -> bool:
    """True when the delay system of eqs. (32)-(33) is asymptotically stable (no roots with
    Re s ≥ 0 and |1 - r| < 1). Units as `g_of_jw`."""
    return nyquist_encircles_minus_one(mbar_over_m, L, K_D, K_P, B) == 0


def quasi_polynomial_pade_roots(
    mbar_over_m: float, L: float, K_D: float, K_P: float, B: float, order: int = 1
) -> np.ndarray:
    """Roots [1/s] of D(s) - N(s) P(s) with e^{-Ls} replaced by its (order, order) Padé approximant
    P = q(-s)/q(s): the polynomial D q - N q(-s). A cross-check of the Nyquist result for small L."""
    r = mbar_over_m
    c = [1.0]
    for k in range(1, order + 1):  # Padé numerator coefficients of e^{-x}, ascending powers
        c.append(c[-1] * (order - k + 1) / ((2 * order - k + 1) * k))
    q_plus = np.array([c[k] * L**k for k in range(order + 1)][::-1])  # q(s), descending
    q_minus = np.array([c[k] * (-L) ** k for k in range(order + 1)][::-1])  # q(-s)
    D = np.array([1.0, r * K_D, r * K_P + B])
    N = np.array([1.0 - r, 0.0, B])
    return np.roots(np.polysub(np.polymul(D, q_plus), np.polymul(N, q_minus)))


def routh_bound(L: float, zeta: float, w_n: float, B: float) -> float:
    """Smallest stable r = M̄/M of the delay system for small r, from 1 - e^{-Ls} ≈ Ls in eq. (32).

    The characteristic polynomial becomes L(1 - r) s³ + r s² + (r K_D + L B) s + r K_P
    (K_D = 2ζω_n, K_P = ω_n²; w_n in rad/s, B in 1/s², L in s) and Routh-Hurwitz requires
    r (r K_D + L B) > L (1 - r) r K_P, i.e. r > L (K_P - B) / (K_D + L K_P). For B << K_P and
    L K_P << K_D this is ≈ L K_P / K_D = L ω_n / (2ζ).
    """
    K_D, K_P = 2.0 * zeta * w_n, w_n * w_n
    return L * (K_P - B) / (K_D + L * K_P)


# ---------------------------------------------------------------------------------------------
# Exact discrete-time loop: PlantModel (linear, ZOH) + TdcLaw


def _law_params(law_params: TdcParams | dict | None, mbar_p: float) -> TdcParams:
    if law_params is None:
        base = TdcParams()
    elif isinstance(law_params, dict):
        base = TdcParams(**law_params)
    else:
        base = replace(law_params)
    base.Mbar_p = mbar_p
    return base


def _reduced_plant(plant: Any, L: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZOH discretization (Ad, Bd, C) of the plant in the coordinates y = [v_p, a_p, q].

    [v_p, a_p, q] is a closed subsystem of `PlantModel.augmented_matrix` (x_p and the gas mass
    only integrate it: eq. (8) form M v̈ + M (c_d/m_p) v̇ + M ((A_p B_p + k_d)/m_p) v = ρQ), so
    this drops the accelerometer-invisible static modes (constant x_p, p, gas mass) exactly.
    C picks a_p [m/s²]; Bd is per volt of V_valve.
    """
    aug = np.array(plant.augmented_matrix(), dtype=float)
    A = aug[:4, :4]  # x, v, p, q
    Bc = aug[:4, 5]  # per volt of V_valve
    T = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-plant.kd / plant.m, -plant.cd / plant.m, plant.Ap / plant.m, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    Ared = (T @ A) @ np.linalg.pinv(T)
    if not np.allclose(Ared @ T, T @ A, rtol=1e-9, atol=1e-9 * np.max(np.abs(T @ A))):
        raise AssertionError("[v, a, q] is not a closed subsystem of the plant")
    Bred = T @ Bc
    big = np.zeros((4, 4))
    big[:3, :3] = Ared * L
    big[:3, 3] = Bred * L
    e = expm(big)
    return e[:3, :3], e[:3, 3], np.array([0.0, 1.0, 0.0])


def discrete_loop_matrix(
    mbar_p: float, plant_params: dict | None = None, law_params: TdcParams | dict | None = None, L: float = 1e-3
) -> np.ndarray:
    """Closed-loop transition matrix Φ of the sampled loop, z_{k+1} = Φ z_k.

    z_k = [v_p, a_p, q at t_k | a_{k-1}, v_{k-1}, Vp_{k-1} (, jerk_{k-1} if jerk_delay = 1)]
    (index 0..5(6); `_reduced_plant`: x_p, P - P0 and the gas mass only integrate these). The plant is discretized
    exactly with the input V_valve held over [t_k, t_k + L] (as `PlantModel.step` does); the sensor
    is linear (gain sensor_sensitivity, no noise, ADC, clipping or valve saturation), the law is
    `TdcLaw.sample` without clipping. mbar_p in V/(m/s³), L in s. The chamber must be linear and
    hysteresis off.
    """
    law = _law_params(law_params, mbar_p)
    plant = PlantModel(dict(plant_params or {}))
    if plant.nonlinear or plant.hyst:
        raise ValueError("the discrete loop model needs a linear plant (nonlinear_chamber off, hyst_force 0)")
    Ad, Bd, C = _reduced_plant(plant, L)
    C = C * plant.sens / law.sensor_sensitivity  # a_k as the law sees it [m/s²]
    n = 3

    jd = int(law.jerk_delay)
    nz = n + 3 + jd
    ia, iv, ivp = n, n + 1, n + 2
    ij = n + 3
    unit = np.eye(nz)
    a_k = np.zeros(nz)
    a_k[:n] = C
    half = math.pi * law.a_leak * L
    alpha, beta = (1.0 - half) / (1.0 + half), 0.5 * L / (1.0 + half)
    v_k = alpha * unit[iv] + beta * (a_k + unit[ia])
    jerk_k = (a_k - unit[ia]) / L
    j = jerk_k if jd == 0 else unit[ij]
    K_D, K_P = desired_gains(law.zeta, law.f_n)
    vp_k = unit[ivp] - mbar_p * j + mbar_p * (-K_D * a_k - K_P * v_k)
    rho = law.valve_tau / L if law.valve_inversion else 0.0
    vc_k = (1.0 + rho) * vp_k - rho * unit[ivp]
    if not law.enabled:
        vp_k = np.zeros(nz)
        vc_k = np.zeros(nz)

    phi = np.zeros((nz, nz))
    phi[:n, :n] = Ad
    phi[:n, :] += np.outer(Bd, vc_k)
    phi[ia] = a_k
    phi[iv] = v_k
    phi[ivp] = vp_k
    if jd:
        phi[ij] = jerk_k
    return phi


def drift_mode(phi: np.ndarray) -> np.ndarray | None:
    """The closed loop's structural eigenvector at z = 1 of `discrete_loop_matrix`, or None.

    Constant payload velocity v_p = v0 fed by a constant valve flow q = K·Vp (chamber pressure
    steady, a_p = 0), with the law at a = v_est = jerk = 0 and V'_c = Vp = 1 V: an equilibrium of
    the loop for every M̄', because an accelerometer (with the leaky integrator) cannot see a
    constant velocity and the TDE accumulates V'_c. It never shows in a_p and is independent of the
    gains, so it is not the stability boundary studied here; `discrete_loop_poles` removes it.
    """
    n = phi.shape[0]
    w = np.zeros(n)
    w[5] = 1.0  # Vp_{k-1}
    d = phi - np.eye(n)
    cols = d[:, [0, 2]]  # unknown v0, q0
    sol, *_ = np.linalg.lstsq(cols, -d[:, 5], rcond=None)
    w[0], w[2] = sol
    if np.max(np.abs(d @ w)) > 1e-9 * max(1.0, np.max(np.abs(w))):
        return None
    return w


def discrete_loop_poles(
    mbar_p: float,
    plant_params: dict | None = None,
    law_params: TdcParams | dict | None = None,
    L: float = 1e-3,
    include_drift: bool = False,
) -> np.ndarray:
    """Eigenvalues (z-plane, dimensionless) of `discrete_loop_matrix`; arguments as there.

    Unless include_drift, one eigenvalue z = 1 (the accelerometer-invisible `drift_mode`) is
    removed exactly by deflation (the map induced on the quotient space by its eigenvector).
    """
    phi = discrete_loop_matrix(mbar_p, plant_params, law_params, L)
    w = None if include_drift else drift_mode(phi)
    if w is None:
        return np.linalg.eigvals(phi)
    i = 5  # w[5] = 1: quotient by span(w), coordinates e_j, j != 5
    keep = [j for j in range(phi.shape[0]) if j != i]
    proj = np.eye(phi.shape[0]) - np.outer(w, np.eye(phi.shape[0])[i])
    reduced = (proj @ phi)[np.ix_(keep, keep)]
    return np.linalg.eigvals(reduced)


def loop_modes(
    mbar_p: float, plant_params: dict | None = None, law_params: TdcParams | dict | None = None, L: float = 1e-3
) -> dict[str, float]:
    """The sampled loop's dominant modes in s-plane terms (s = ln z / L of `discrete_loop_poles`):
    `real_pole` [1/s], the slowest real pole; `pair_hz` [Hz] and `pair_zeta` [1], the natural frequency
    |s|/2π and damping -Re s/|s| of the complex pair closest to the unit circle (nan without one)."""
    z = discrete_loop_poles(mbar_p, plant_params, law_params, L).astype(complex)
    s = np.log(z) / L
    real = s[np.abs(z.imag) < 1e-12]
    pairs = s[z.imag > 1e-12]
    out = {"real_pole": float(real.real.max()) if real.size else math.nan, "pair_hz": math.nan,
           "pair_zeta": math.nan}
    if pairs.size:
        p = pairs[np.argmax(np.abs(z[z.imag > 1e-12]))]
        out["pair_hz"] = float(abs(p) / (2 * np.pi))
        out["pair_zeta"] = float(-p.real / abs(p))
    return out


def spectral_radius(
    mbar_p: float, plant_params: dict | None = None, law_params: TdcParams | dict | None = None, L: float = 1e-3
) -> float:
    """max |z| over the closed-loop poles of the sampled loop (stable iff < 1)."""
    return float(np.max(np.abs(discrete_loop_poles(mbar_p, plant_params, law_params, L))))


def dominant_pole_frequency(
    mbar_p: float, plant_params: dict | None = None, law_params: TdcParams | dict | None = None, L: float = 1e-3
) -> float:
    """|arg z| / (2π L) of the largest-modulus closed-loop pole [Hz]."""
    z = discrete_loop_poles(mbar_p, plant_params, law_params, L)
    zi = z[np.argmax(np.abs(z))]
    return float(abs(np.angle(zi)) / (2.0 * np.pi * L))


# ---------------------------------------------------------------------------------------------
# Time simulation of PlantModel + TdcLaw


@dataclass
class SimResult:
    """Outcome of `simulate_loop`: sampled payload acceleration a_p [m/s²], applied V_valve [V],
    growth = max|a| over the last quarter / max|a| over the first quarter, the fraction of the last
    quarter's samples with the valve at its limit, and the verdict."""

    a_p: np.ndarray
    v_valve: np.ndarray
    growth: float
    sat_fraction: float
    stable: bool


def simulate_loop(
    mbar_p: float,
    plant_params: dict | None = None,
    law_params: TdcParams | dict | None = None,
    L: float = 1e-3,
    duration: float | None = None,
    x_p0: float = 1e-4,
    linear: bool = True,
) -> SimResult:
    """Plain-Python loop: at t_k the law samples `acc_sensor`, then `PlantModel.step(t_k, L, ...)`
    holds its V_valve (the co-simulation master's order). Disturbance: start at x_p0 [m] at rest.

    duration [s] defaults to 8000 samples. linear=True: ADC off (adc_bits 0) and all ranges/limits at
    1e300, so the loop is exactly the one of `discrete_loop_matrix`; verdict stable iff the envelope
    shrinks (growth < 1: last quarter below first quarter, immune to the round-off floor).
    linear=False: the plant's ADC, adc_range and valve_limit and the law's v_limit as given
    (defaults: 16 bit, ±10 V); verdict stable iff the valve is at its limit in at most 15 % of the
    last quarter's samples (an unstable loop ends in a saturated limit cycle: at the upper end a
    ~240 Hz ±10 V chatter with |a| of only a few LSB) and the envelope does not grow beyond
    quantization level (growth < 1 or max|a| < 5 LSB).
    """
    pp = dict(plant_params or {})
    pp["x_p0"] = x_p0
    law = _law_params(law_params, mbar_p)
    if linear:
        pp.update(adc_bits=0, adc_range=1e300, valve_limit=1e300)
        law.v_limit = 1e300
    plant = PlantModel(pp)
    ctl = TdcLaw(law)
    steps = 8000 if duration is None else int(round(duration / L))
    acc = np.empty(steps)
    vv = np.empty(steps)
    zero = (0.0, 0.0, 0.0)
    a0 = max(abs(plant.a_p), 1e-300)
    for k in range(steps):
        acc[k] = plant.a_p
        v = ctl.sample(plant.acc_sensor, L)
        vv[k] = v
        if linear and (abs(acc[k]) > 1e8 * a0 or abs(v) > 1e100):  # diverged: stop before overflow
            acc[k:] = acc[k]
            vv[k:] = v
            break
        plant.step(k * L, L, (v, *zero, 0.0))
    q = steps // 4
    late = np.max(np.abs(acc[3 * q :]))
    early = np.max(np.abs(acc[:q]))
    growth = late / early if early > 0 else (math.inf if late > 0 else 0.0)
    vlim = min(law.v_limit, plant.vlim)
    sat_fraction = float(np.mean(np.abs(vv[3 * q :]) >= vlim * (1 - 1e-12)))
    if linear:
        stable = growth < 1.0
    else:
        lsb_acc = plant.lsb / plant.sens if plant.lsb else 0.0
        stable = sat_fraction <= 0.15 and (growth < 1.0 or late < 5 * lsb_acc)
    return SimResult(acc, vv, float(growth), sat_fraction, bool(stable))


# ---------------------------------------------------------------------------------------------
# Stability range in M̄'


def _bisect(f, lo: float, hi: float, rel_tol: float) -> float:
    flo = f(lo)
    while hi - lo > rel_tol * hi:
        mid = math.sqrt(lo * hi)
        if (f(mid) < 1.0) == (flo < 1.0):
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def stable_intervals(
    plant_params: dict | None = None,
    law_params: TdcParams | dict | None = None,
    L: float = 1e-3,
    rel_tol: float = 1e-6,
    search: tuple[float, float] = (1e-6, 10.0),
    points: int = 300,
) -> list[tuple[float, float]]:
    """All intervals (low, high) of M̄' [V/(m/s³)] where the sampled loop's spectral radius is < 1.

    A log grid of `points` values of M̄'/M' over `search` locates them; the ends are refined by
    bisection (geometric midpoints) to relative tolerance rel_tol. An interval reaching an end of
    the grid gets 0 (below) or inf (above) there. Divide by `plant_M_prime(plant_params)` for M̄/M.
    """
    Mp = plant_M_prime(plant_params)
    grid = np.geomspace(search[0], search[1], points) * Mp

    def rho(m: float) -> float:
        return spectral_radius(m, plant_params, law_params, L)

    stable = np.array([rho(m) < 1.0 for m in grid])
    out = []
    i = 0
    while i < points:
        if not stable[i]:
            i += 1
            continue
        j = i
        while j + 1 < points and stable[j + 1]:
            j += 1
        low = 0.0 if i == 0 else _bisect(rho, grid[i - 1], grid[i], rel_tol)
        high = math.inf if j == points - 1 else _bisect(rho, grid[j], grid[j + 1], rel_tol)
        out.append((float(low), float(high)))
        i = j + 1
    return out


def stability_range(
    plant_params: dict | None = None,
    law_params: TdcParams | dict | None = None,
    L: float = 1e-3,
    rel_tol: float = 1e-6,
    ref_ratio: float | None = None,
) -> tuple[float, float]:
    """(low, high) M̄' [V/(m/s³)]: the ends of the stable interval of the sampled loop that contains
    M̄' = ref_ratio·M', found by bisection on the spectral radius. ref_ratio None (default): the
    interval with the smallest spectral radius (the TDC operating range). (nan, nan) if there is
    no such stable interval (e.g. without valve inversion at L = 1 ms).

    Other, disjoint stable intervals (with a damped diaphragm, tiny M̄' ≈ the passive isolator is
    stable too) are listed by `stable_intervals`.
    """
    intervals = stable_intervals(plant_params, law_params, L, rel_tol)
    if ref_ratio is not None:
        ref = ref_ratio * plant_M_prime(plant_params)
        for low, high in intervals:
            if low <= ref <= high:
                return (low, high)
        return (math.nan, math.nan)
    if not intervals:
        return (math.nan, math.nan)

    def best(iv: tuple[float, float]) -> float:
        lo = iv[0] if iv[0] > 0 else iv[1] * 1e-3
        hi = iv[1] if math.isfinite(iv[1]) else iv[0] * 1e3
        ms = np.geomspace(lo, hi, 41)[1:-1]
        return min(spectral_radius(m, plant_params, law_params, L) for m in ms)

    return min(intervals, key=best)


@dataclass
class RangeReport:
    """`stability_range` ends with time-simulation confirmation at (1 ∓ margin) × each end."""

    low: float  # V/(m/s3)
    high: float  # V/(m/s3)
    low_ratio: float  # low / M'
    high_ratio: float  # high / M'
    linear_ok: bool  # the linear simulation agrees (stable inside, unstable outside) at both ends
    full_ok: bool  # the same with ADC and valve saturation (PlantModel defaults or given)
    detail: dict


def confirm_range(
    plant_params: dict | None = None,
    law_params: TdcParams | dict | None = None,
    L: float = 1e-3,
    margin: float = 0.1,
    duration: float | None = None,
) -> RangeReport:
    """`stability_range` plus simulations at low·(1 ∓ margin), high·(1 ± margin), linear and full."""
    low, high = stability_range(plant_params, law_params, L)
    Mp = plant_M_prime(plant_params)
    if not math.isfinite(low) or low <= 0 or not math.isfinite(high):
        raise ValueError(f"no bounded stable interval to confirm: ({low}, {high})")
    probes = {
        "below_low": (low * (1 - margin), False),
        "above_low": (low * (1 + margin), True),
        "below_high": (high * (1 - margin), True),
        "above_high": (high * (1 + margin), False),
    }
    detail: dict = {}
    lin_ok = full_ok = True
    for name, (m, expect) in probes.items():
        lin = simulate_loop(m, plant_params, law_params, L, duration=duration, linear=True)
        full = simulate_loop(m, plant_params, law_params, L, duration=duration, linear=False)
        detail[name] = {
            "Mbar_p": m,
            "spectral_radius": spectral_radius(m, plant_params, law_params, L),
            "linear_stable": lin.stable,
            "linear_growth": lin.growth,
            "full_stable": full.stable,
            "full_sat_fraction": full.sat_fraction,
            "full_growth": full.growth,
        }
        lin_ok &= lin.stable == expect
        full_ok &= full.stable == expect
    return RangeReport(low, high, low / Mp, high / Mp, lin_ok, full_ok, detail)


# ---------------------------------------------------------------------------------------------
# Figure


def nyquist_figure(
    path: str | Path,
    ratios: tuple[float, ...] = (0.5, 0.8, 1.3, 1.9, 2.0, 2.2),
    L: float = 1e-3,
    zeta: float = 1.0,
    f_n: float = 22.0,
    B: float | None = None,
) -> Path:
    """PNG of g(jω) (eq. 34) for M̄ = ratio·M, like the paper's Fig. 16 (ζ = 1, f_n = 22 Hz, L = 1 ms,
    B of Table 2 unless given). Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    K_D, K_P = desired_gains(zeta, f_n)
    B = plant_B() if B is None else B
    omega = np.concatenate([np.linspace(0.0, 2e3, 20001), np.linspace(2e3, 20 * 2 * np.pi / L, 200001)[1:]])
    fig, axes = plt.subplots(2, 3, figsize=(12, 8))
    for ax, r in zip(axes.ravel(), ratios, strict=False):
        g = g_of_jw(omega, r, L, K_D, K_P, B)
        ax.plot(g.real, g.imag, lw=0.6, label="g(jω), ω ≥ 0")
        ax.plot(g.real, -g.imag, lw=0.6, color="C0", alpha=0.5, label="g(jω), ω ≤ 0")
        t = np.linspace(0, 2 * np.pi, 361)
        ax.plot(abs(1 - r) * np.cos(t), abs(1 - r) * np.sin(t), "k:", lw=0.8,
                label="circle of radius |1 - M̄/M| (the limit as ω → ∞)")
        ax.plot([-1], [0], "r+", ms=12, mew=2, ls="none", label="the point -1")
        gm = round(float(gain_margin_db(r)), 2) + 0.0  # + 0.0: no "-0.00 dB" at M̄ = 2M
        ax.set_title(f"M̄ = {r:g} M   GM = {gm:.2f} dB")
        ax.set(xlabel="Re g(jω) [1]", ylabel="Im g(jω) [1]")
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
        lim = max(1.5, 1.1 * float(np.max(np.abs(g))))
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
    fig.suptitle(f"Nyquist of g(jω), eq. (34): ζ = {zeta:g}, f_n = {f_n:g} Hz, L = {L * 1e3:g} ms, B = {B:.1f} 1/s²")
    handles, labels = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    path = Path(path)
    save_figure(fig, path)
    plt.close(fig)
    return path
