"""Calibration of the passive plant's un-modeled diaphragm against the paper's passive figures.

The paper (Table 2) gives only the pneumatic spring, ``B = n A_p^2 P0 / V_t = 13 482 N/m`` (P0 = 3.51
bar gauge, docs/plant.md), i.e. 1.98 Hz with the 87 kg payload; its passive measurements (Fig. 8,
Table 3, section 4.2.2) belong to a stiffer, lightly damped isolator. The difference is the rubber
diaphragm, left un-modeled in the paper (``E_diaphragm`` of eq. (1)) and modeled in the plant as a
spring ``k_d`` and a viscous damper ``c_d`` between base and payload. This module fits ``k_d`` and
``c_d`` to the four passive figures the paper reports, as *the paper's estimators would report them*:

* ``transmissibility_peak`` (9.8406), ``transmissibility_rms_1_10hz`` (2.8345) and
  ``transmissibility_rms_10_30hz`` (0.0445): eq. (27) H1 estimate, Hann window, 0.2 Hz bins, 50
  non-overlapping averages (:func:`pvi_cosim.analysis.spectra.transmissibility`) of the passive response
  to the ``seismic`` scenario's ground motion (``Jumping(seed=1)``, 260 s, first 10 s discarded);
* ``settling_time_2pct_s`` (3.10 s): :func:`pvi_cosim.analysis.spectra.settling_time` of the payload
  acceleration after the ``hammer`` scenario's blow (-200 N half-sine, 8 ms, at t = 1 s; 8 s run),
  with ``final_value = 0`` (the rest position) and a band of 2 % of the peak excursion.

Both are computed exactly as ``pvi_cosim/metrics.py`` computes them from a co-simulation run, but
from a fast linear simulator (:class:`PassiveSimulator`): with the valve closed, a linear chamber
and no hysteresis the plant is LTI, and its exact discretization on the 1 ms grid (same held inputs
as ``PlantModel``: force held, base with constant acceleration inside the step) is run with
``scipy.signal.lfilter`` on the modal coordinates -- a 260 s run takes a few milliseconds.

The fit minimises ``sum_i w_i * log(figure_i / paper_i)**2`` over ``log(k_d/k_start), log(c_d/c_start)`` with
``scipy.optimize.minimize`` (Nelder-Mead). See ``docs/calibration.md`` for the procedure, the
definitions and the results. Run ``python -m pvi_cosim.design.calibrate`` to repeat the fit.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from scipy import linalg, optimize
from scipy import signal as sp_signal

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.signals import sources as signals
from pvi_cosim.toolchain.physics import plant_module

__all__ = [
    "FIGURES",
    "PAPER",
    "CalibrationResult",
    "PassiveSimulator",
    "calibrate",
    "main",
    "objective",
    "passive_figures",
]

#: The paper's passive figures (Table 3, Fig. 8 text, section 4.2.2), keyed as in metrics.json.
PAPER: dict[str, float] = {
    "transmissibility_peak": 9.8406,
    "transmissibility_rms_1_10hz": 2.8345,
    "transmissibility_rms_10_30hz": 0.0445,
    "settling_time_2pct_s": 3.10,
}
FIGURES = tuple(PAPER)

#: Default objective weights (equal: each figure's log-ratio counts the same).
DEFAULT_WEIGHTS: dict[str, float] = dict.fromkeys(FIGURES, 1.0)

#: Documented start point of the fit: the provisional diaphragm of the first plant version.
START = (30000.0, 200.0)

# The scenarios' experiments (scenarios/seismic.yaml, scenarios/hammer.yaml).
STEP = 1e-3  # s, communication step L
SEISMIC_STOP = 260.0  # s
SEISMIC_TRANSIENT = 10.0  # s discarded before the spectra
RESOLUTION = 0.2  # Hz
AVERAGES = 50
HAMMER_STOP = 8.0  # s
HAMMER_AMPLITUDE = -200.0  # N (downward)
HAMMER_WIDTH = 0.008  # s
HAMMER_TIME = 1.0  # s


# --------------------------------------------------------------------------------------------
# Fast linear simulator of the passive plant


class PassiveSimulator:
    """Exact-discretization simulator of the passive plant (valve closed) on a uniform grid.

    States ``s = [x_p, v_p, p = P - P0]`` (valve flow and gas-mass deviation stay 0 with the
    valve closed); inputs per step ``u_k = [F_d, x_base, v_base, a_base]`` sampled at ``t_k``.
    Inside a step the force is held and the base follows ``x_b + v_b s + a_b s^2/2`` -- the
    same held inputs as ``PlantModel.step``. The equations are those of ``docs/plant.md`` with the
    linear chamber (eq. (2)) and no hysteresis:

        m_p v' = A_p p + F_d - k_d (x_p - x_b) - c_d (v_p - v_b),   p' = -B_p (v_p - v_b),
        B_p = n A_p P0 / V_t.

    ``s_{k+1} = A s_k + B u_k`` with ``[A B] = expm(M h)`` of the augmented matrix (scipy), and the
    recorded payload acceleration ``a_p(t_{k+1}) = C s_{k+1} + D u_k`` is evaluated like the
    plant's output (force still held, base extrapolated to the end of the step). The recursion is
    run per mode with ``scipy.signal.lfilter`` (eigen-decomposition of A), so it costs a few ms
    per 10^5 steps.

    Parameters
    ----------
    params : mapping, optional
        Plant parameters overriding the plant's ``DEFAULTS`` (``m_p`` [kg], ``A_p`` [m2], ``V_t``
        [m3], ``P0`` [Pa], ``n_poly`` [1], ``k_d`` [N/m], ``c_d`` [N s/m]). ``nonlinear_chamber``
        and ``hyst_force`` must stay off (the model is linear only then).
    step : float
        Grid step h [s].
    """

    def __init__(self, params: Mapping[str, Any] | None = None, step: float = STEP) -> None:
        p = dict(plant_module().DEFAULTS)
        p.update(params or {})
        if p["nonlinear_chamber"] or float(p["hyst_force"]) != 0.0:
            raise ValueError("PassiveSimulator needs the linear chamber and hyst_force = 0")
        m, Ap, Vt, P0, n = (float(p[k]) for k in ("m_p", "A_p", "V_t", "P0", "n_poly"))
        kd, cd = float(p["k_d"]), float(p["c_d"])
        if not (kd >= 0 and cd >= 0 and m > 0):
            raise ValueError(f"need k_d >= 0, c_d >= 0 and m_p > 0 (got {kd}, {cd}, {m})")
        h = float(step)
        Bp = n * Ap * P0 / Vt
        self.params, self.step = p, h
        # Augmented state [x, v, p | F_d, x_b, v_b, a_b]; x_b' = v_b, v_b' = a_b, F_d and a_b held.
        M = np.zeros((7, 7))
        M[0, 1] = 1.0
        M[1, :] = [-kd / m, -cd / m, Ap / m, 1.0 / m, kd / m, cd / m, 0.0]
        M[2, 1], M[2, 5] = -Bp, Bp
        M[4, 5] = 1.0
        M[5, 6] = 1.0
        phi = linalg.expm(M * h)
        self.A = phi[:3, :3]
        self.B = phi[:3, 3:]
        self.C = np.array([-kd / m, -cd / m, Ap / m])
        self.D = np.array([1.0 / m, kd / m, (kd * h + cd) / m, (kd * h * h / 2 + cd * h) / m])
        lam, V = np.linalg.eig(self.A)
        self._lam = lam
        self._V = V
        self._Winv_B = np.linalg.solve(V, self.B.astype(complex))
        self._CV = self.C @ V

    @property
    def stiffness(self) -> float:
        """Total linearized stiffness B + k_d [N/m]."""
        p = self.params
        return float(p["n_poly"]) * float(p["A_p"]) ** 2 * float(p["P0"]) / float(p["V_t"]) + float(p["k_d"])

    def states(self, u: np.ndarray) -> np.ndarray:
        """States after each step: row k is ``s_{k+1}`` for the inputs ``u`` (shape (N, 4)), from rest."""
        z = self._modal(u)
        return np.real(z @ self._V.T)

    def _modal(self, u: np.ndarray) -> np.ndarray:
        drive = u @ self._Winv_B.T  # (N, 3) complex
        z = np.empty_like(drive)
        for i, lam in enumerate(self._lam):
            z[:, i] = sp_signal.lfilter([1.0], [1.0, -lam], drive[:, i])
        return z

    def payload_acceleration(self, force: np.ndarray, x_b: np.ndarray, v_b: np.ndarray,
                             a_b: np.ndarray) -> np.ndarray:
        """Recorded payload acceleration ``a_p`` [m/s2] on the grid t_0..t_N, like a co-simulation.

        The inputs are the N+1 grid samples of the force [N] and base motion [m, m/s, m/s2]
        (the master feeds sample k to the step [t_k, t_k+1]; the last sample is not used). The
        plant starts at rest at x_p = 0 with the inputs at 0 (as at ``fmi2ExitInitializationMode``
        before any input is set), so row 0 is 0 and row k+1 is the output after step k.
        """
        u = np.column_stack([force, x_b, v_b, a_b])[:-1]
        z = self._modal(u)
        a = np.real(z @ self._CV) + u @ self.D
        return np.concatenate([[0.0], a])


# --------------------------------------------------------------------------------------------
# The two experiments


@lru_cache(maxsize=8)
def seismic_signals(seed: int = 1) -> tuple[np.ndarray, ...]:
    """Grid t [s] and the ``Jumping(seed)`` ground motion x [m], v [m/s], a [m/s2] of the seismic scenario."""
    t = np.arange(round(SEISMIC_STOP / STEP) + 1) * STEP
    motion = signals.Jumping(seed=seed).base_motion(t)
    out = (t, motion.x, motion.v, motion.a)
    for arr in out:
        arr.setflags(write=False)
    return out


@lru_cache(maxsize=1)
def hammer_signals() -> tuple[np.ndarray, np.ndarray]:
    """Grid t [s] and the step-averaged hammer force [N] of the hammer scenario."""
    t = np.arange(round(HAMMER_STOP / STEP) + 1) * STEP
    force = signals.Hammer(HAMMER_AMPLITUDE, HAMMER_WIDTH, [HAMMER_TIME]).force(t)
    for arr in (t, force):
        arr.setflags(write=False)
    return t, force


def seismic_figures(sim: PassiveSimulator, seed: int = 1) -> dict[str, float]:
    """Transmissibility figures (peak, its frequency, band RMS) of the passive seismic case."""
    t, x, v, a = seismic_signals(seed)
    a_p = sim.payload_acceleration(np.zeros_like(t), x, v, a)
    keep = t >= t[0] + SEISMIC_TRANSIENT
    f, T = analysis.transmissibility(a[keep], a_p[keep], 1.0 / STEP, resolution=RESOLUTION, averages=AVERAGES)
    return analysis.transmissibility_metrics(f, T)


def hammer_figures(sim: PassiveSimulator) -> dict[str, float]:
    """2 % settling time [s] and peak |a_p| [m/s2] of the passive hammer case."""
    t, force = hammer_signals()
    zero = np.zeros_like(t)
    a_p = sim.payload_acceleration(force, zero, zero, zero)
    return {
        "settling_time_2pct_s": analysis.settling_time(t, a_p, fraction=0.02, event_time=HAMMER_TIME,
                                                       final_value=0.0),
        "peak_response": float(np.max(np.abs(a_p[t >= HAMMER_TIME]))),
    }


def passive_figures(k_d: float, c_d: float, *, seed: int | Sequence[int] = 1,
                    params: Mapping[str, Any] | None = None) -> dict[str, float]:
    """The paper's four passive figures (and two diagnostics) for a diaphragm ``k_d``, ``c_d``.

    Parameters
    ----------
    k_d : float
        Diaphragm stiffness [N/m].
    c_d : float
        Diaphragm viscous damping [N s/m].
    seed : int or sequence of int
        Seed(s) of the seismic scenario's ``Jumping`` ground motion (the scenario uses 1). With
        several seeds the transmissibility figures are the means over the seeds.
    params : mapping, optional
        Other plant parameters (default: the plant's ``DEFAULTS``).

    Returns
    -------
    dict
        ``transmissibility_peak`` [1], ``transmissibility_rms_1_10hz`` [1],
        ``transmissibility_rms_10_30hz`` [1], ``settling_time_2pct_s`` [s] -- the keys of
        :data:`PAPER` -- plus ``transmissibility_peak_freq`` [Hz] (of the first seed) and
        ``peak_response`` [m/s2] (peak |a_p| after the blow, which sets the 2 % band).
    """
    sim = PassiveSimulator({**dict(params or {}), "k_d": float(k_d), "c_d": float(c_d)})
    seeds = [seed] if isinstance(seed, int) else list(seed)
    if not seeds:
        raise ValueError("need at least one seed")
    per_seed = [seismic_figures(sim, s) for s in seeds]
    out = dict(per_seed[0])
    for name in ("transmissibility_peak", "transmissibility_rms_1_10hz", "transmissibility_rms_10_30hz"):
        out[name] = float(np.mean([f[name] for f in per_seed]))
    out.update(hammer_figures(sim))
    return out


def _log_errors(fig: Mapping[str, float], weights: Mapping[str, float]) -> float:
    total = 0.0
    for name, wi in weights.items():
        if wi == 0:
            continue
        value = fig[name]
        if not (value > 0 and math.isfinite(value)):
            return math.inf
        total += wi * math.log(value / PAPER[name]) ** 2
    return total


def objective(k_d: float, c_d: float, *, weights: Mapping[str, float] | None = None,
              seed: int | Sequence[int] = 1, params: Mapping[str, Any] | None = None) -> float:
    """``sum_i w_i log(figure_i / PAPER_i)^2`` [1] for the diaphragm ``k_d`` [N/m], ``c_d`` [N s/m].

    ``weights`` maps figure names (keys of :data:`PAPER`) to weights (default: all 1). A figure
    that cannot be computed (e.g. no settling within the 8 s record) gives ``inf``.
    """
    if not (k_d >= 0 and c_d >= 0):
        return math.inf
    w = DEFAULT_WEIGHTS if weights is None else weights
    return _log_errors(passive_figures(k_d, c_d, seed=seed, params=params), w)


# --------------------------------------------------------------------------------------------
# The fit


@dataclass
class CalibrationResult:
    """Outcome of :func:`calibrate`.

    Attributes
    ----------
    k_d : float
        Fitted diaphragm stiffness [N/m].
    c_d : float
        Fitted diaphragm viscous damping [N s/m].
    cost : float
        Objective at the fit [1] (weighted sum of squared log-ratios).
    figures : dict
        :func:`passive_figures` at the fit.
    paper : dict
        The paper's values (:data:`PAPER`).
    start : tuple
        Start point (k_d [N/m], c_d [N s/m]).
    weights, seeds
        Objective weights and seismic seeds used.
    natural_frequency : float
        Undamped natural frequency sqrt((B + k_d)/m_p)/2pi [Hz].
    damping_ratio : float
        c_d / (2 sqrt((B + k_d) m_p)) [1].
    evaluations : int
        Objective evaluations.
    success : bool
        The optimizer's convergence flag.
    message : str
        The optimizer's message.
    wall_time_s : float
        Wall time of the fit [s].
    """

    k_d: float
    c_d: float
    cost: float
    figures: dict[str, float]
    paper: dict[str, float]
    start: tuple[float, float]
    weights: dict[str, float]
    seeds: tuple[int, ...]
    natural_frequency: float
    damping_ratio: float
    evaluations: int
    success: bool
    message: str
    wall_time_s: float
    history: list[tuple[float, float, float]] = field(default_factory=list, repr=False)

    def relative_errors(self) -> dict[str, float]:
        """figure / paper - 1 [1] per figure."""
        return {k: self.figures[k] / v - 1.0 for k, v in self.paper.items()}

    def table(self) -> str:
        """Plain-text table: figure, paper, achieved, relative error."""
        lines = [f"{'figure':<30} {'paper':>9} {'achieved':>10} {'error':>8}"]
        for k, e in self.relative_errors().items():
            lines.append(f"{k:<30} {self.paper[k]:>9.4f} {self.figures[k]:>10.4f} {100 * e:>+7.2f}%")
        return "\n".join(lines)


def calibrate(start: tuple[float, float] = START, *, weights: Mapping[str, float] | None = None,
              seeds: Sequence[int] = (1,), params: Mapping[str, Any] | None = None,
              xatol: float = 1e-4, fatol: float = 1e-8, maxiter: int = 400) -> CalibrationResult:
    """Fit the diaphragm stiffness and damping to the paper's passive figures.

    Minimises :func:`objective` over ``(log k_d, log c_d)`` with ``scipy.optimize.minimize``
    (Nelder-Mead: the objective is piecewise smooth only -- the peak jumps between 0.2 Hz bins and
    the settling instant between half-periods of the ringing -- so a derivative-free simplex is
    used). Log-parameters keep both positive and make the simplex scale-free.

    Parameters
    ----------
    start : (float, float)
        Start point ``(k_d [N/m], c_d [N s/m])``; default :data:`START` (30 000 N/m, 200 N s/m,
        the plant's provisional diaphragm).
    weights : mapping, optional
        Weight per figure (keys of :data:`PAPER`); default all 1.
    seeds : sequence of int
        Seismic ground-motion seeds whose mean transmissibility figures are fitted (default the
        scenario's seed 1 only).
    params : mapping, optional
        Other plant parameters (default: the plant's ``DEFAULTS``).
    xatol, fatol, maxiter
        Nelder-Mead tolerances on log-parameters [1] and on the objective [1], iteration limit.

    Returns
    -------
    CalibrationResult
    """
    w = dict(DEFAULT_WEIGHTS if weights is None else weights)
    unknown = sorted(set(w) - set(PAPER))
    if unknown:
        raise ValueError(f"unknown figures in weights: {', '.join(unknown)}")
    seeds = tuple(int(s) for s in seeds)
    history: list[tuple[float, float, float]] = []
    # The simplex works on log(k / k_start): at z = 0 the objective sees the start point itself (exp(0) is
    # exactly 1), not exp(log(start)), which misses it by a few ulps with any libm. The initial simplex is
    # scipy's default for log(start) (+5 % per coordinate), shifted to the origin.
    base = np.asarray(start, dtype=float)
    if not (np.all(base > 0) and np.all(np.isfinite(base))):
        raise ValueError(f"start: need positive k_d and c_d, got {tuple(start)}")
    log_base = np.log(base)
    simplex = np.zeros((3, 2))
    simplex[1, 0], simplex[2, 1] = 0.05 * log_base[0], 0.05 * log_base[1]

    def point(z: np.ndarray) -> tuple[float, float]:
        return float(base[0] * math.exp(z[0])), float(base[1] * math.exp(z[1]))

    def fun(z: np.ndarray) -> float:
        kd, cd = point(z)
        value = objective(kd, cd, weights=w, seed=seeds, params=params)
        history.append((kd, cd, value))
        return value

    t0 = time.perf_counter()
    res = optimize.minimize(fun, np.zeros(2), method="Nelder-Mead",
                            options={"xatol": xatol, "fatol": fatol, "maxiter": maxiter,
                                     "initial_simplex": simplex})
    wall = time.perf_counter() - t0
    # The result is the best point the objective was evaluated at, with the cost it gave there: recomputing
    # a point from res.x could land an ulp away, where the piecewise objective may differ.
    kd, cd, cost = min(history, key=lambda h: h[2])
    figures = passive_figures(kd, cd, seed=seeds, params=params)
    sim = PassiveSimulator({**dict(params or {}), "k_d": kd, "c_d": cd})
    k, m = sim.stiffness, float(sim.params["m_p"])
    return CalibrationResult(
        k_d=kd, c_d=cd, cost=float(cost), figures=figures, paper=dict(PAPER),
        start=(float(start[0]), float(start[1])), weights=w, seeds=seeds,
        natural_frequency=math.sqrt(k / m) / (2 * math.pi), damping_ratio=cd / (2 * math.sqrt(k * m)),
        evaluations=int(res.nfev), success=bool(res.success), message=str(res.message), wall_time_s=wall,
        history=history,
    )


# --------------------------------------------------------------------------------------------
# Command line


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pvi_cosim.design.calibrate``: run the fit and print it; returns the exit status."""
    parser = argparse.ArgumentParser(prog="pvi-cosim calibrate",
                                     description="Fit the diaphragm k_d, c_d of the passive plant to the "
                                     "paper's passive figures (docs/calibration.md).")
    parser.add_argument("--start", nargs=2, type=float, default=START, metavar=("K_D", "C_D"),
                        help="start point [N/m] [N s/m] (default %(default)s)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[1], metavar="SEED",
                        help="Jumping ground-motion seeds whose mean figures are fitted (default 1)")
    parser.add_argument("--weight", action="append", default=[], metavar="FIGURE=W",
                        help="objective weight of a figure (repeatable; default all 1)")
    parser.add_argument("--check-seeds", nargs="*", type=int, default=[2, 3], metavar="SEED",
                        help="also report the figures at the fit for these seeds (default 2 3)")
    args = parser.parse_args(None if argv is None else list(argv))
    weights = dict(DEFAULT_WEIGHTS)
    for item in args.weight:
        name, sep, value = item.partition("=")
        if not sep or name not in PAPER:
            parser.error(f"--weight {item!r}: expected FIGURE=W with FIGURE one of {', '.join(PAPER)}")
        weights[name] = float(value)
    res = calibrate(tuple(args.start), weights=weights, seeds=args.seeds)
    print(f"start k_d = {res.start[0]:.6g} N/m, c_d = {res.start[1]:.6g} N.s/m; seeds {list(res.seeds)}; "
          f"weights {res.weights}")
    print(f"Nelder-Mead: {res.message} ({res.evaluations} evaluations, {res.wall_time_s:.1f} s)")
    print(f"fit   k_d = {res.k_d:.6g} N/m, c_d = {res.c_d:.6g} N.s/m, cost = {res.cost:.6g}")
    print(f"      f_n = {res.natural_frequency:.4f} Hz, zeta = {res.damping_ratio:.5f}, "
          f"peak bin at {res.figures['transmissibility_peak_freq']:.1f} Hz")
    print(res.table())
    for s in args.check_seeds:
        f = passive_figures(res.k_d, res.c_d, seed=s)
        print(f"seed {s}: " + ", ".join(f"{k} = {f[k]:.4f}" for k in FIGURES[:3]))
    return 0 if res.success and math.isfinite(res.cost) else 1


if __name__ == "__main__":
    raise SystemExit(main())
