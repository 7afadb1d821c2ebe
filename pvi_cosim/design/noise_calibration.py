"""Calibration of the sensor chain's open parameter against the paper's TDE error (``pvi-cosim calibrate-noise``).

The datasheets fix the accelerometer's noise floor (PCB 393B31) and the converter's resolution
(ds1103: 16 bits over ±10 V) but not the converter's own input noise (the ds1103 data give it only
through a signal-to-noise ratio). That noise is fitted here, as the diaphragm was fitted to the
passive figures (docs/calibration.md): the seismic scenario's ``tdc`` case (realistic rig, x100
conditioning gain, levelling on) in the plain-Python loop of :mod:`pvi_cosim.design.loops`, the TDE error
ratio computed as ``pvi-cosim run`` computes it (:func:`pvi_cosim.analysis.metrics.case_metrics`: off-line H
from the true payload acceleration, Savitzky-Golay jerk, first 50 ms skipped), and
``scipy.optimize.brentq`` on ``adc_noise_rms`` for ratio = 0.031 (the paper's, section 4.3).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy import optimize

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.design import calibrate, rig
from pvi_cosim.design.loops import make_law, run_loop

PAPER_TDE_SEISMIC = 0.031  # (H - Hhat)_rms / H_rms = 3.53e-4 / 1.13e-2, section 4.3
TDC = {"Mbar_p": 0.04, "f_n": 3.50141, "zeta": 1.0, "a_leak": 0.1}


def seismic_tdc(plant: Mapping[str, Any], stop: float = calibrate.SEISMIC_STOP,
                controller: Mapping[str, Any] = TDC) -> dict[str, np.ndarray]:
    """The seismic scenario's tdc case (with levelling) over ``stop`` seconds in the plain loop."""
    t, x, v, a = calibrate.seismic_signals(1)
    n = round(stop / calibrate.STEP)
    lev = make_law("levelling", rig.levelling_params("tdc", controller))
    out = run_loop(make_law("tdc", controller), plant, calibrate.STEP, x_base=x[:n + 1], v_base=v[:n + 1],
                   a_base=a[:n + 1], levelling=lev)
    out["base_acceleration"] = a[:n + 1]
    return out


def tde_ratio(resp: Mapping[str, np.ndarray], mbar_p: float = TDC["Mbar_p"]) -> tuple[float, float, float]:
    """(TDE error ratio, rms H, rms(H - Hhat)) as metrics.case_metrics computes them."""
    fs = 1.0 / calibrate.STEP
    skip = max(1, int(0.05 * fs))
    H = analysis.offline_H(resp["Vc_prime"], resp["a_p"], fs, mbar_p)[skip:]
    hhat = resp["Hhat"][skip:]
    ok = np.isfinite(H) & np.isfinite(hhat)
    return analysis.tde_error_ratio(H, hhat), analysis.rms(H[ok]), analysis.rms(H[ok] - hhat[ok])


def fit(stop: float, bracket: tuple[float, float] = (0.0, 3e-3), target: float = PAPER_TDE_SEISMIC,
        log: Any = print) -> float:
    """The adc_noise_rms [V] for which the seismic TDE error ratio is ``target``."""
    base = rig.plant_params("seismic")

    def f(noise: float) -> float:
        r, h, e = tde_ratio(seismic_tdc({**base, "adc_noise_rms": noise}, stop))
        log(f"  adc_noise_rms = {noise:.4e} V: TDE error {r:.5f} (H rms {h:.4g} V, (H - Hhat) rms {e:.4g} V)")
        return r - target

    return float(optimize.brentq(f, *bracket, xtol=2e-6, rtol=1e-3))


def main(argv: Sequence[str] | None = None) -> int:
    """``pvi-cosim calibrate-noise``: fit the converter noise to the paper's TDE error; print it."""
    parser = argparse.ArgumentParser(prog="pvi-cosim calibrate-noise",
                                     description="Fit the converter's input noise (adc_noise_rms) so that the "
                                     "seismic TDE error ratio is the paper's 0.031 (docs/calibration.md).")
    parser.add_argument("--stop", type=float, default=calibrate.SEISMIC_STOP,
                        help="simulated seconds per evaluation (default 260, the seismic scenario)")
    parser.add_argument("--target", type=float, default=PAPER_TDE_SEISMIC, help="TDE error ratio to meet")
    args = parser.parse_args(None if argv is None else list(argv))
    t0 = time.perf_counter()
    noise = fit(args.stop, target=args.target)
    lsb = 2 * 10.0 / 2**16
    gain = rig.GAIN["seismic"]
    print(f"adc_noise_rms = {noise:.4g} V ({noise / lsb:.2f} LSB at the converter; "
          f"{noise / gain / rig.SENSITIVITY:.3g} m/s2 referred to the payload at x{gain:g}) "
          f"in {time.perf_counter() - t0:.0f} s")
    ratio = tde_ratio(seismic_tdc({**rig.plant_params("seismic"), "adc_noise_rms": noise}, args.stop))[0]
    print(f"check: TDE error {ratio:.4f} (target {args.target})")
    return 0 if math.isfinite(ratio) else 1


if __name__ == "__main__":
    raise SystemExit(main())
