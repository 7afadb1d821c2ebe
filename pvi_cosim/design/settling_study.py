"""The hammer settling-time gap (issue #17, item 4): candidates modelled as options, run, compared.

The paper's TDC settles in 0.99 s after the hammer blow; the simulated one in about 0.1 s. Each
candidate below is a plant option (docs/plant.md) or another reading of the measurement, run on the
realistic hammer rig (:mod:`pvi_cosim.design.rig`) in the plain-Python loop of :mod:`pvi_cosim.design.loops` with
the scenarios' tdc gains and levelling, and scored by the 2 % settling time of ``pvi-cosim run``.
The passive figures are run alongside: a candidate only explains the gap if they stay calibrated.

``pvi-cosim settling-study`` prints the table (docs/findings.md records it).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.design import calibrate, pid_tuning, rig
from pvi_cosim.design.loops import make_law, run_loop

TDC = {"Mbar_p": 0.04, "f_n": 3.50141, "zeta": 1.0, "a_leak": 0.1}
BLOW = pid_tuning.BLOW_TIME

#: name -> (plant options, what it models)
OPTIONS: dict[str, tuple[dict[str, Any], str]] = {
    "baseline": ({}, "realistic rig (flow-control valve, IEPE corner 0.016 Hz, no structural mode)"),
    "orifice 7 bar": ({"valve_model": 1, "supply_pressure": 7.0e5}, "orifice valve, 7 bar abs supply"),
    "orifice 5.5 bar": ({"valve_model": 1, "supply_pressure": 5.5e5}, "orifice valve, 5.5 bar abs supply"),
    "high-pass 0.1 Hz": ({"sensor_hp_hz": 0.1}, "accelerometer high-pass at its 0.1 Hz (5 %) lower limit"),
    "high-pass 0.5 Hz": ({"sensor_hp_hz": 0.5}, "a much stiffer coupling, 0.5 Hz"),
    "mode 80 Hz": ({"mode_hz": 80.0, "mode_zeta": 0.02}, "table-top mode at 80 Hz, zeta 0.02, seen by the sensor"),
    "mode 100 Hz": ({"mode_hz": 100.0, "mode_zeta": 0.02}, "table-top mode at 100 Hz, zeta 0.02"),
    "mode 100 Hz, zeta 0.05": ({"mode_hz": 100.0, "mode_zeta": 0.05}, "table-top mode at 100 Hz, zeta 0.05"),
    "mode 120 Hz": ({"mode_hz": 120.0, "mode_zeta": 0.02}, "table-top mode at 120 Hz, zeta 0.02"),
    "mode 150 Hz": ({"mode_hz": 150.0, "mode_zeta": 0.02}, "table-top mode at 150 Hz, zeta 0.02"),
    "mode 300 Hz": ({"mode_hz": 300.0, "mode_zeta": 0.02}, "table-top mode at 300 Hz, zeta 0.02"),
}

#: Quantity on which settling is read: name -> (column, final value rule, band reference).
QUANTITIES = ("a_p", "acc_sensor", "x_p", "a_p, 2 % of the free ringing")


def _run(plant: Mapping[str, Any], controller: Mapping[str, Any] | None, horizon: float) -> dict[str, np.ndarray]:
    force = pid_tuning.hammer_force(horizon)
    if controller is None:
        return run_loop(None, plant, pid_tuning.STEP, force=force)
    lev = make_law("levelling", rig.levelling_params("tdc", controller))
    return run_loop(make_law("tdc", controller), plant, pid_tuning.STEP, force=force, stop_if=1e3, levelling=lev)


def settling(resp: Mapping[str, np.ndarray], quantity: str = "a_p") -> float:
    """2 % settling time [s] after the blow of ``quantity`` (see QUANTITIES)."""
    t = resp["time"]
    if quantity == "acc_sensor":
        y = resp["acc_sensor"] / rig.SENSITIVITY
    elif quantity == "x_p":
        y = resp["x_p"]
    else:
        y = resp["a_p"]
    if not np.all(np.isfinite(y)):
        return math.nan
    ref = None
    if quantity.startswith("a_p, 2 %"):
        after = t >= BLOW + pid_tuning.BLOW_WIDTH
        ref = float(np.max(np.abs(y[after])))
    return analysis.settling_time(t, y, fraction=0.02, event_time=BLOW, final_value=0.0, reference=ref)


def passive_seismic(plant: Mapping[str, Any]) -> dict[str, float]:
    """The passive seismic figures read from the payload accelerometer (as the rig measured them: a
    table-top mode shows there) on the seismic scenario's converter gain; from the true a_p they do
    not depend on any option here (valve closed)."""
    t, x, v, a = calibrate.seismic_signals(1)
    resp = run_loop(None, {**plant, "conditioning_gain": rig.GAIN["seismic"]}, calibrate.STEP,
                    x_base=x, v_base=v, a_base=a)
    keep = t >= t[0] + calibrate.SEISMIC_TRANSIENT
    f, T = analysis.transmissibility(a[keep], resp["acc_sensor"][keep] / rig.SENSITIVITY, 1.0 / calibrate.STEP,
                                     resolution=calibrate.RESOLUTION, averages=calibrate.AVERAGES)
    return analysis.transmissibility_metrics(f, T)


def valve_saturation(resp: Mapping[str, np.ndarray]) -> tuple[float, bool]:
    """(share of the samples after the blow with the valve at its limit, whether hammer.yaml's own
    saturation check calls the run a limit cycle): a settling time read from such a run is the
    actuator's, not the loop's."""
    from pvi_cosim.analysis import saturation
    from pvi_cosim.core.resources import scenarios_dir
    from pvi_cosim.scenario.schema import Scenario

    spec = Scenario.load(scenarios_dir() / "hammer.yaml").model.saturation["controller.V_valve"]
    t, v = resp["time"], np.asarray(resp["V_valve"], dtype=float)
    after = t >= BLOW
    share = float(np.mean(np.abs(v[after]) >= spec.limit)) if after.any() else math.nan
    return share, saturation.first_violation(t, v, spec) is not None


def study(horizon: float = 20.0, seismic: bool = False) -> list[dict[str, Any]]:
    rows = []
    for name, (opts, what) in OPTIONS.items():
        plant = {**rig.plant_params("hammer"), **opts}
        tdc, passive = _run(plant, TDC, horizon), _run(plant, None, horizon)
        row = {"option": name, "models": what}
        for q in QUANTITIES:
            row[f"tdc {q}"] = settling(tdc, q)
            row[f"passive {q}"] = settling(passive, q)
        row["tdc valve saturated"], row["tdc limit cycle"] = valve_saturation(tdc)
        if seismic and (name == "baseline" or name.startswith("mode")):
            row.update({f"passive {k}": v for k, v in passive_seismic(plant).items()})
        rows.append(row)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """``pvi-cosim settling-study``: print the settling time of tdc and passive per option and quantity."""
    parser = argparse.ArgumentParser(prog="pvi-cosim settling-study",
                                     description="Candidates for the hammer settling-time gap (docs/findings.md).")
    parser.add_argument("--horizon", type=float, default=20.0, help="simulated seconds after t = 0 (default 20)")
    parser.add_argument("--seismic", action="store_true", help="also the passive seismic figures per option")
    args = parser.parse_args(None if argv is None else list(argv))
    rows = study(args.horizon, args.seismic)
    for row in rows:
        print(f"{row['option']}: {row['models']}")
        for q in QUANTITIES:
            print(f"    settling on {q:<28} tdc {row[f'tdc {q}']:8.4f} s   passive {row[f'passive {q}']:8.4f} s")
        print(f"    tdc: valve at its limit for {100 * row['tdc valve saturated']:.0f} % of the samples after the "
              f"blow; {'a limit cycle' if row['tdc limit cycle'] else 'no limit cycle'} by hammer.yaml's "
              "saturation check")
        for k in ("transmissibility_peak", "transmissibility_rms_1_10hz", "transmissibility_rms_10_30hz"):
            if f"passive {k}" in row:
                print(f"    passive {k} {row[f'passive {k}']:.4g}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
