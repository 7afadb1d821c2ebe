"""The `tdc_tuned` design: a small documented grid search over the TDC gains (M̄', ζ, f_n).

Goal (issue "beyond the paper"): beat the paper's TDC on every seismic figure (transmissibility
peak 0.1932, RMS |T| 0.1291 in 1-10 Hz and 0.0618 in 10-30 Hz) and also beat the passive isolator
in 10-30 Hz (0.0445), which the paper's design does not, without giving up the hammer settling
time and with a stability margin in M̄'.

Procedure (``pvi-cosim tune-tdc``):

1. grid ``M̄' x f_n x ζ`` (defaults below);
2. each point runs the seismic experiment (the ``seismic`` scenario's ground motion, 260 s) and the
   hammer blow on the realistic rig of those scenarios (:mod:`pvi_cosim.design.rig`: sensor noise, the
   16-bit converter behind x100 / x1 conditioning gains, the levelling loop designed for the point)
   through the plain-Python loop of :mod:`pvi_cosim.design.loops` (the FMUs' own modules, the master's
   ordering) and computes the figures exactly as ``pvi-cosim run`` does (:mod:`pvi_cosim.analysis.spectra`).
   Sensor noise now limits M̄' (the paper's "lower M̄' until the noise vanishes"): a high M̄' feeds the
   noise to the valve, and the payload motion it causes shows as a transmissibility peak where the
   ground has no energy;
3. score = ``max_i figure_i / target_i`` over the three seismic figures, with the 10-30 Hz target
   ``min(paper TDC, paper passive)``; a point qualifies if score < 1, the hammer settles no later
   than the paper's TDC (0.99 s) and the sampled loop's stability range in M̄'
   (:func:`pvi_cosim.analysis.stability.stability_range`) leaves at least 6 dB on both sides;
4. the qualifying point with the smallest score is `tdc_tuned`.

The stability margin is reported as ``20 log10(M̄'_high / M̄')`` and ``20 log10(M̄' / M̄'_low)``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.analysis import stability
from pvi_cosim.core.atomic import write_text
from pvi_cosim.design import calibrate, pid_tuning, rig
from pvi_cosim.design.loops import make_law, run_loop

TARGETS = {
    "transmissibility_peak": 0.1932,
    "transmissibility_rms_1_10hz": 0.1291,
    "transmissibility_rms_10_30hz": min(0.0618, 0.0445),
}
HAMMER_TARGET_S = 0.99
MIN_MARGIN_DB = 6.0
GRID = {
    "Mbar_p": (0.06, 0.1, 0.15, 0.2, 0.3, 0.45),
    "f_n": (3.5014, 7.0, 14.0, 22.0),
    "zeta": (0.7, 1.0, 1.5),
}
SEISMIC_PLANT = rig.plant_params("seismic")  # as scenarios/seismic.yaml
HAMMER_PLANT = rig.plant_params("hammer")


@dataclass
class Candidate:
    Mbar_p: float
    f_n: float
    zeta: float
    transmissibility_peak: float
    transmissibility_rms_1_10hz: float
    transmissibility_rms_10_30hz: float
    settling_time_2pct_s: float
    mbar_low: float
    mbar_high: float
    score: float

    @property
    def margin_db(self) -> tuple[float, float]:
        return (20 * math.log10(self.Mbar_p / self.mbar_low) if self.mbar_low > 0 else math.inf,
                20 * math.log10(self.mbar_high / self.Mbar_p))

    @property
    def qualifies(self) -> bool:
        lo, hi = self.margin_db
        return (self.score < 1.0 and self.settling_time_2pct_s <= HAMMER_TARGET_S
                and min(lo, hi) >= MIN_MARGIN_DB)


def _levelling(params: dict[str, float]):  # noqa: ANN202 - a levelling law
    return make_law("levelling", rig.levelling_params("tdc", params))


def seismic_figures(params: dict[str, float], seed: int = 1, stop: float | None = None) -> dict[str, float]:
    """Seismic transmissibility figures of TDC at ``params`` (the seismic scenario's estimator);
    ``stop`` [s]: a shorter record for a first look (all its segments averaged)."""
    t, x, v, a = calibrate.seismic_signals(seed)
    n = len(t) if stop is None else round(stop / calibrate.STEP) + 1
    t, x, v, a = t[:n], x[:n], v[:n], a[:n]
    resp = run_loop(make_law("tdc", params), SEISMIC_PLANT, calibrate.STEP, x_base=x, v_base=v, a_base=a,
                    stop_if=1e3, levelling=_levelling(params))
    if not np.all(np.isfinite(resp["a_p"])) or np.max(np.abs(resp["x_p"])) > STROKE:
        return {k: math.inf for k in TARGETS}
    keep = t >= t[0] + calibrate.SEISMIC_TRANSIENT
    averages = calibrate.AVERAGES if stop is None else None
    f, T = analysis.transmissibility(a[keep], resp["a_p"][keep], 1.0 / calibrate.STEP,
                                     resolution=calibrate.RESOLUTION, averages=averages)
    return analysis.transmissibility_metrics(f, T)


STROKE = 0.02  # m, the scenarios' x_p limit


def hammer_settling(params: dict[str, float]) -> float:
    resp = run_loop(make_law("tdc", params), HAMMER_PLANT, pid_tuning.STEP, force=pid_tuning.hammer_force(8.0),
                    stop_if=1e3, levelling=_levelling(params))
    ts = pid_tuning.settling(resp)
    return ts if math.isfinite(ts) else math.inf


def evaluate(Mbar_p: float, f_n: float, zeta: float, stop: float | None = None) -> Candidate:
    params = {"Mbar_p": Mbar_p, "f_n": f_n, "zeta": zeta}
    fig = seismic_figures(params, stop=stop)
    score = max(fig[k] / TARGETS[k] for k in TARGETS)
    low, high = stability.stability_range(None, {"f_n": f_n, "zeta": zeta}, 1e-3, rel_tol=1e-4)
    return Candidate(Mbar_p, f_n, zeta, *(float(fig[k]) for k in TARGETS), hammer_settling(params),
                     float(low), float(high), float(score))


def search(grid: dict[str, Sequence[float]] | None = None, *, progress: bool = True,
           stop: float | None = None) -> tuple[Candidate | None, list[Candidate]]:
    """Evaluate the grid; returns (the best qualifying candidate or None, every candidate)."""
    g = grid or GRID
    points = list(itertools.product(g["Mbar_p"], g["f_n"], g["zeta"]))
    from tqdm import tqdm

    out = [evaluate(*p, stop=stop) for p in tqdm(points, desc="tdc grid", disable=not progress, unit="pt")]
    ok = [c for c in out if c.qualifies]
    return (min(ok, key=lambda c: c.score) if ok else None), out


def main(argv: Sequence[str] | None = None) -> int:
    """``pvi-cosim tune-tdc``: run the grid search and print the table and the chosen point."""
    parser = argparse.ArgumentParser(prog="pvi-cosim tune-tdc", description="Grid search of TDC gains that "
                                     "beat the paper's TDC on every seismic figure (docs/findings.md).")
    parser.add_argument("--json", metavar="PATH", help="also write every candidate to this JSON file")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--stop", type=float, default=None,
                        help="seismic record [s] for a first look (default: the scenario's 260 s)")
    args = parser.parse_args(None if argv is None else list(argv))
    t0 = time.perf_counter()
    best, rows = search(progress=not args.quiet, stop=args.stop)
    print(f"{'Mbar_p':>7} {'f_n':>7} {'zeta':>5} {'T peak':>8} {'rms1-10':>8} {'rms10-30':>9} {'settle':>7} "
          f"{'margin dB (low/high)':>21} score")
    for c in rows:
        lo, hi = c.margin_db
        print(f"{c.Mbar_p:7.3g} {c.f_n:7.4g} {c.zeta:5.2g} {c.transmissibility_peak:8.4g} "
              f"{c.transmissibility_rms_1_10hz:8.4g} {c.transmissibility_rms_10_30hz:9.4g} "
              f"{c.settling_time_2pct_s:7.4g} {lo:10.1f} {hi:10.1f} {c.score:6.3f}{' *' if c.qualifies else ''}")
    print(f"{len(rows)} points in {time.perf_counter() - t0:.0f} s; * qualifies")
    if args.json:
        write_text(Path(args.json), json.dumps([asdict(c) for c in rows], indent=1))
    if best is None:
        print("no grid point qualifies")
        return 1
    lo, hi = best.margin_db
    print(f"tdc_tuned: Mbar_p = {best.Mbar_p:g}, f_n = {best.f_n:g} Hz, zeta = {best.zeta:g}; score {best.score:.3f}; "
          f"stable for {best.mbar_low:.4g} < Mbar_p < {best.mbar_high:.4g} (margins {lo:.1f} / {hi:.1f} dB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
