"""``pvi-cosim design-levelling``: the levelling gains and margins for a controller case, and
(``--cost``) what the levelling costs on the seismic transmissibility above 1 Hz (docs/levelling.md)."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

import numpy as np

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.design import calibrate, levelling, rig
from pvi_cosim.design.loops import make_law, run_loop


def main(argv: list[str] | None = None) -> int:
    """``pvi-cosim design-levelling KIND [NAME=VALUE ...] [--fc HZ]``: print gains and margins."""
    parser = argparse.ArgumentParser(prog="pvi-cosim design-levelling",
                                     description="Levelling gains for a TDC or PID case (docs/levelling.md).")
    parser.add_argument("kind", choices=("tdc", "pid"))
    parser.add_argument("params", nargs="*", metavar="NAME=VALUE", help="controller parameters, e.g. Mbar_p=0.04")
    parser.add_argument("--fc", type=float, default=0.05, help="crossover frequency [Hz] (default 0.05)")
    parser.add_argument("--cost", action="store_true",
                        help="also run the seismic scenario's record with and without levelling (realistic rig) "
                        "and print the transmissibility figures above 1 Hz")
    args = parser.parse_args(argv)
    try:
        params = {k: float(v) for k, v in (p.split("=", 1) for p in args.params)}
    except ValueError:
        parser.error("parameters are NAME=VALUE with a number as VALUE")
    inner = levelling.tdc_inner(params) if args.kind == "tdc" else levelling.pid_inner(params)
    gains = levelling.design(inner, args.fc)
    print("levelling: {" + ", ".join(f"{k}: {v:.4g}" for k, v in gains.items()) + "}")
    m = levelling.loop_margins(inner, gains)
    print(f"crossover {m['crossover_hz']:.4f} Hz, phase margin {m['phase_margin_deg']:.1f} deg, closed-loop "
          f"-3 dB bandwidth {m['bandwidth_hz']:.4f} Hz, closed-loop peak {m['peak_closed_loop']:.3f}")
    if args.cost:
        for label, fig in seismic_cost(args.kind, params, args.fc).items():
            print(f"{label}: " + ", ".join(f"{k} {v:.4g}" for k, v in fig.items()))
    return 0


def seismic_cost(kind: str, params: Mapping[str, Any], f_c: float = 0.05) -> dict[str, dict[str, float]]:
    """Seismic figures (260 s, realistic rig) without and with levelling: T peak over bins >= 1 Hz,
    the band RMS values, the largest |x_p| [mm]."""
    t, x, v, a = calibrate.seismic_signals(1)
    keep = t >= t[0] + calibrate.SEISMIC_TRANSIENT
    out = {}
    for label, level in (("without levelling", False), ("with levelling", True)):
        lev = make_law("levelling", rig.levelling_params(kind, params, f_c=f_c)) if level else None
        resp = run_loop(make_law(kind, params), rig.plant_params("seismic"), calibrate.STEP, x_base=x, v_base=v,
                        a_base=a, levelling=lev)
        f, T = analysis.transmissibility(a[keep], resp["a_p"][keep], 1.0 / calibrate.STEP,
                                         resolution=calibrate.RESOLUTION, averages=calibrate.AVERAGES)
        above = f >= 1.0
        fig = analysis.transmissibility_metrics(f, T)
        out[label] = {"T peak >= 1 Hz": float(np.max(np.abs(T[above]))),
                      "T peak >= 0.4 Hz": fig["transmissibility_peak"],
                      "RMS 1-10 Hz": fig["transmissibility_rms_1_10hz"],
                      "RMS 10-30 Hz": fig["transmissibility_rms_10_30hz"],
                      "max |x_p| mm": 1e3 * float(np.max(np.abs(resp["x_p"])))}
    return out
