"""Tuning of the PID baseline (`PidController`) on the hammer experiment.

The paper compares TDC with the PID of its reference [7] only through the settling time (about
65 % shorter than passive there). The baseline is therefore tuned for that figure, on the same
plant and the same blow as the ``hammer`` scenario, with a robustness constraint so that it is not
tuned onto the edge of instability:

* plant: the realistic rig of the hammer scenario (:mod:`pvi_cosim.design.rig`: calibrated diaphragm,
  accelerometer noise, x1 conditioning gain, 16-bit converter with its calibrated noise, ±10 V
  valve) with the height levelling designed for each candidate (crossover 0.05 Hz), via the
  plain-Python loop of :mod:`pvi_cosim.design.loops` (the same modules the FMUs wrap, the master's
  ordering, L = 1 ms);
* disturbance: the hammer scenario's blow (-200 N half-sine, 8 ms, at t = 1 s);
* objective: the 2 % settling time of the payload acceleration after the blow
  (:func:`pvi_cosim.analysis.spectra.settling_time`, the metric of ``pvi-cosim run``), plus
  ``1e-3 x`` the time-weighted absolute acceleration (ITAE, normalised by the passive one) to
  break ties between candidates that settle equally fast;
* constraints: **6 dB gain margin** -- the same loop with all three gains doubled must still settle
  within the horizon; and **command resolution** -- one quantization step of the accelerometer's
  16-bit ADC (0.30 mm/s²) moves the command by at most 1 % of the valve range through the
  derivative path, ``kd * LSB <= 0.1 V``, otherwise the optimum is an ever larger ``kd`` that
  bangs the valve between its limits on every blow and on sensor noise (a candidate that fails
  either costs ``10 + horizon``). The valve does saturate during the 200 N blow for every useful
  gain (kd = 10 V/(m/s²) already asks for 23 V), as it does for TDC;
* search: ``scipy.optimize.minimize(method="Nelder-Mead")`` over ``log(kp, ki, kd)`` from a
  feasible start (``START``; the model-based ``PidParams`` triple pole at 10 Hz is unstable with
  the valve lag).

``pvi-cosim tune-pid`` runs it and prints the gains; the shipped scenarios' ``pid`` case uses the
result (docs/pid.md records the run).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import optimize

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.design import calibrate, rig
from pvi_cosim.design.loops import make_law, run_loop
from pvi_cosim.signals import sources as signals

# The hammer scenario's blow and grid, as the calibration uses them.
STEP = calibrate.STEP
BLOW_TIME = calibrate.HAMMER_TIME
BLOW_AMPLITUDE = calibrate.HAMMER_AMPLITUDE
BLOW_WIDTH = calibrate.HAMMER_WIDTH
GAIN_MARGIN_FACTOR = 2.0  # 6 dB
GAINS = ("kp", "ki", "kd")
LSB_ACC = 20.0 / 2**16 / (10.0 / 9.80665)  # m/s2 per ADC code: 16 bits over ±10 V at 10 V/g
KD_MAX = 0.1 / LSB_ACC  # V/(m/s2): one code moves the command by <= 0.1 V
#: Feasible start: stable, and stable with the gains doubled (the model-based PidParams defaults are not).
START = {"kp": 1000.0, "ki": 1000.0, "kd": 100.0}


def hammer_force(horizon: float = 8.0, step: float = STEP) -> np.ndarray:
    """Step-averaged hammer force [N] on the grid ``k * step`` up to ``horizon`` [s]."""
    t = np.arange(round(horizon / step) + 1) * step
    return signals.Hammer(BLOW_AMPLITUDE, BLOW_WIDTH, [BLOW_TIME]).force(t)


#: The hammer scenario's plant (the realistic rig).
HAMMER_PLANT = rig.plant_params("hammer")


def hammer_response(gains: Mapping[str, float] | None, *, horizon: float = 8.0,
                    plant_params: Mapping[str, Any] | None = HAMMER_PLANT,
                    law_params: Mapping[str, Any] | None = None, levelled: bool = True) -> dict[str, np.ndarray]:
    """Payload response to the blow with the PID at ``gains`` (None: passive isolator, no levelling);
    ``levelled``: with the levelling loop designed for these gains (as the scenarios' pid case)."""
    force = hammer_force(horizon)
    law = None if gains is None else make_law("pid", {**dict(law_params or {}), **gains})
    lev = None
    if law is not None and levelled:
        lev = make_law("levelling", rig.levelling_params("pid", {**dict(law_params or {}), **gains}, plant_params))
    return run_loop(law, plant_params, STEP, force=force, stop_if=1e3, levelling=lev)


def settling(resp: Mapping[str, np.ndarray]) -> float:
    """2 % settling time [s] of ``a_p`` after the blow; nan if it does not settle (or diverged)."""
    a = resp["a_p"]
    if not np.all(np.isfinite(a)):
        return math.nan
    return analysis.settling_time(resp["time"], a, fraction=0.02, event_time=BLOW_TIME, final_value=0.0)



def itae(resp: Mapping[str, np.ndarray]) -> float:
    t, a = resp["time"], resp["a_p"]
    after = t >= BLOW_TIME
    return float(np.sum((t[after] - BLOW_TIME) * np.abs(a[after])) * STEP)


@dataclass
class PidTuning:
    gains: dict[str, float]
    settling_time_s: float
    settling_time_2x_s: float  # with all gains doubled (the 6 dB margin check)
    peak_command_v: float  # max |V_valve| during the blow
    passive_settling_time_s: float
    evaluations: int
    wall_time_s: float
    start: dict[str, float] = field(default_factory=dict)

    @property
    def improvement(self) -> float:
        """Settling-time reduction against passive (0.65 = 65 % shorter)."""
        return 1.0 - self.settling_time_s / self.passive_settling_time_s


def tune(start: Mapping[str, float] | None = None, *, horizon: float = 8.0, max_evaluations: int = 300,
         plant_params: Mapping[str, Any] | None = HAMMER_PLANT) -> PidTuning:
    """Run the documented search; returns the tuned gains and their figures."""
    t0 = time.perf_counter()
    defaults = make_law("pid").p  # type: ignore[attr-defined]
    x0 = {g: float((start or START).get(g, getattr(defaults, g))) for g in GAINS}
    passive = hammer_response(None, horizon=horizon, plant_params=plant_params)
    itae_passive = itae(passive)
    fail = 10.0 + horizon
    count = 0

    def cost(z: np.ndarray) -> float:
        nonlocal count
        count += 1
        gains = dict(zip(GAINS, np.exp(z), strict=True))
        resp = hammer_response(gains, horizon=horizon, plant_params=plant_params)
        ts = settling(resp)
        if not math.isfinite(ts) or gains["kd"] > KD_MAX:
            return fail
        doubled = {g: GAIN_MARGIN_FACTOR * v for g, v in gains.items()}
        if not math.isfinite(settling(hammer_response(doubled, horizon=horizon, plant_params=plant_params))):
            return fail
        return ts + 1e-3 * itae(resp) / itae_passive

    z0 = np.log([x0[g] for g in GAINS])
    res = optimize.minimize(cost, z0, method="Nelder-Mead",
                            options={"maxfev": max_evaluations, "xatol": 1e-3, "fatol": 1e-5,
                                     "initial_simplex": z0 + np.vstack([np.zeros(3), 0.5 * np.eye(3)])})
    gains = {g: float(f"{v:.4g}") for g, v in zip(GAINS, np.exp(res.x), strict=True)}
    resp = hammer_response(gains, horizon=horizon, plant_params=plant_params)
    ts = settling(resp)
    ts2 = settling(hammer_response({g: GAIN_MARGIN_FACTOR * v for g, v in gains.items()}, horizon=horizon,
                                   plant_params=plant_params))
    return PidTuning(gains, ts, ts2, float(np.max(np.abs(resp["V_valve"]))), settling(passive), count,
                     time.perf_counter() - t0, x0)


def main(argv: Sequence[str] | None = None) -> int:
    """``pvi-cosim tune-pid``: run the search and print the gains; returns the exit status."""
    parser = argparse.ArgumentParser(prog="pvi-cosim tune-pid",
                                     description="Tune the PID baseline for the hammer settling time with a "
                                     "6 dB gain margin (docs/pid.md).")
    parser.add_argument("--horizon", type=float, default=8.0,
                        help="simulated seconds per candidate (default 8, the hammer scenario)")
    parser.add_argument("--max-evaluations", type=int, default=300, help="Nelder-Mead budget (default 300)")
    args = parser.parse_args(None if argv is None else list(argv))
    res = tune(horizon=args.horizon, max_evaluations=args.max_evaluations)
    print(f"start {res.start}")
    print(f"tuned kp = {res.gains['kp']:.4g} V/(m/s), ki = {res.gains['ki']:.4g} V/m, kd = {res.gains['kd']:.4g} "
          f"V/(m/s2)  ({res.evaluations} evaluations, {res.wall_time_s:.1f} s)")
    print(f"2 % settling time {res.settling_time_s:.4f} s (passive {res.passive_settling_time_s:.4f} s, "
          f"{100 * res.improvement:.1f} % shorter); with all gains x{GAIN_MARGIN_FACTOR:g}: "
          f"{res.settling_time_2x_s:.4f} s; peak command {res.peak_command_v:.2f} V")
    return 0 if math.isfinite(res.settling_time_s) else 1


if __name__ == "__main__":
    raise SystemExit(main())
