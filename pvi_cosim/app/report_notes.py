"""The report's notes: why simulation and paper differ, with every number they quote computed.

A note is a function of `Facts`; `Facts` holds each number a note may quote, computed from the
scenarios as run (gains, the blow, the estimator's bins), the project's analysis (the sampled loop's
poles from `analysis.stability.discrete_loop_poles`, the passive figures per ground-motion seed from
`design.calibrate`) and the runs' metrics. No note carries a number of its own:
tests/app/test_report_notes.py renders every note from scaled facts and fails on any number that
does not move with them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pvi_cosim.analysis import stability

#: Ground-motion seeds whose passive peaks show the estimator's spread (the scenario uses the first).
SEEDS = (1, 2, 3)


@dataclass(frozen=True)
class Facts:
    mbar_p: float  # tdc's M̄' [V/(m/s³)] (hammer.yaml)
    zeta: float  # tdc's desired damping [1]
    f_n: float  # tdc's desired natural frequency [Hz]
    literal_f_n: float  # tdc_literal's f_n [Hz] (the paper's "22 Hz" as printed)
    real_pole: float  # the sampled tdc loop's slowest real pole [1/s]
    pair_hz: float  # ... and its least damped complex pair [Hz]
    pair_zeta: float  # ... its damping ratio [1]
    resolution: float  # the transmissibility estimator's bin width [Hz] (seismic.yaml)
    blow_ms: float  # the hammer blow's width [ms]
    blow_samples: int  # ... in communication steps
    paper_settling_passive: float  # the paper's passive settling time [s]
    paper_pid_gain: float  # the settling-time improvement of ref. [7]'s PID the paper cites [%]
    seed_peaks: tuple[float, float] = (math.nan, math.nan)  # passive T peak, lowest and highest over SEEDS
    seed_range: tuple[int, int] = (SEEDS[0], SEEDS[-1])  # the first and last of SEEDS
    peak_hz: dict[str, float] = field(default_factory=dict)  # each seismic case's T peak frequency [Hz]

    @property
    def omega_n(self) -> float:
        """tdc's desired natural frequency [rad/s]."""
        return 2 * math.pi * self.f_n

    @property
    def seeds(self) -> str:
        return f"{self.seed_range[0]}-{self.seed_range[1]}"

    def scaled(self, factor: float) -> Facts:
        """Every number times `factor` (integers rounded): what the notes test renders a second time."""
        def scale(v: Any) -> Any:
            if isinstance(v, bool):
                return v
            if isinstance(v, int):
                return round(v * factor) + 1
            if isinstance(v, float):
                return v * factor
            if isinstance(v, tuple):
                return tuple(scale(x) for x in v)
            if isinstance(v, dict):
                return {k: scale(x) for k, x in v.items()}
            return v

        return dataclasses.replace(self, **{f.name: scale(getattr(self, f.name)) for f in dataclasses.fields(self)})


def tdc_law(params: dict[str, Any]) -> dict[str, Any]:
    return {k: params[k] for k in ("zeta", "f_n", "a_leak") if k in params}


def loop_facts(hammer_params: dict[str, Any]) -> dict[str, float]:
    """The sampled loop's dominant modes for the tdc controller's parameters (`stability.loop_modes`)."""
    return stability.loop_modes(float(hammer_params.get("Mbar_p", 0.04)), None, tdc_law(hammer_params))


def passive_seed_peaks() -> tuple[float, float]:
    from pvi_cosim.design import calibrate

    pm = calibrate.plant_module()
    kd, cd = float(pm.DEFAULTS["k_d"]), float(pm.DEFAULTS["c_d"])
    peaks = [calibrate.passive_figures(kd, cd, seed=s)["transmissibility_peak"] for s in SEEDS]
    return min(peaks), max(peaks)


def _g(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


def _loop(f: Facts) -> str:
    return (f"`discrete_loop_poles` for M̄' = {f.mbar_p:g} gives a real pole at {f.real_pole:.3g} s⁻¹ and a pair "
            f"at {f.pair_hz:.3g} Hz, ζ = {f.pair_zeta:.2f}")


def _desired(f: Facts) -> str:
    return f"ζ = {f.zeta:g}, ω_n = {f.omega_n:.3g} rad/s = {f.f_n:.3g} Hz"


def _resonance(f: Facts) -> float:
    """Where a second-order pair's |T| peaks [Hz]: f_n sqrt(1 - 2 ζ²) (nan when it has no peak)."""
    x = 1 - 2 * f.pair_zeta**2
    return f.pair_hz * math.sqrt(x) if x > 0 else math.nan


def _peak_at(f: Facts, case: str) -> str:
    hz = f.peak_hz.get(case)
    return "" if hz is None or not math.isfinite(hz) else f" (the {hz:.3g} Hz bin)"


#: Why simulation and paper differ, by (metric, case); shown where they differ by more than 10 %.
WHY: dict[tuple[str, str], Callable[[Facts], str]] = {
    ("transmissibility_peak", "passive"): lambda f: (
        f"fitted (docs/calibration.md); the {f.resolution:g} Hz-bin peak also depends on the ground-motion "
        f"realisation ({f.seed_peaks[0]:.3g}-{f.seed_peaks[1]:.3g} for seeds {f.seeds}, `design.calibrate`)"),
    ("transmissibility_rms_1_10hz", "passive"): lambda f: (
        "one lightly damped mode cannot meet both band RMS values at the decay rate the paper's "
        f"{f.paper_settling_passive:.2f} s settling time imposes (docs/calibration.md)"),
    ("transmissibility_rms_10_30hz", "passive"): lambda f: "as for 1-10 Hz: a compromise of the two-parameter fit",
    ("transmissibility_peak", "tdc"): lambda f: (
        f"the peak{_peak_at(f, 'tdc')} is the sampled loop's resonance, not the desired dynamics ({_desired(f)}, "
        f"no peak): {_loop(f)}, whose resonance peaks at {_resonance(f):.3g} Hz; the paper's rig, with the same "
        "printed gains, did not show it"),
    ("transmissibility_rms_1_10hz", "tdc"): lambda f: (
        f"|T| in 1-10 Hz follows the sampled loop's pair at {f.pair_hz:.3g} Hz (ζ = {f.pair_zeta:.2f}), not "
        f"the desired dynamics' corner at {f.f_n:.3g} Hz; the paper's rig, with the same printed gains, was "
        "lower there"),
    ("transmissibility_rms_10_30hz", "tdc"): lambda f: (
        f"above the loop's pair at {f.pair_hz:.3g} Hz |T| rolls off; the simulated rig isolates somewhat better "
        "there than the paper's"),
    ("settling_time_2pct_s", "tdc"): lambda f: (
        f"the sampled loop is not the desired dynamics ({_desired(f)}): {_loop(f)}. Of the candidates "
        "run by `pvi-cosim settling-study` (orifice valve, accelerometer high-pass, table-top mode, the "
        "measured quantity) only a lightly damped table-top mode seen by the accelerometer comes near the "
        "paper's figure, and those runs are valve limit cycles by the scenario's own saturation check, "
        "not a settling loop (docs/findings.md)"),
    ("tde_error_ratio_seismic", "tdc"): lambda f: "the converter noise is fitted to this figure (docs/calibration.md)",
    ("tde_error_ratio_hammer", "tdc"): lambda f: (
        f"H - Ĥ = H(t) - H(t - L) up to the differentiators: the {f.blow_ms:.3g} ms blow ({f.blow_samples} "
        "samples, valve saturated) dominates the rms of a record with one blow"),
    ("tde_error_ratio_combined", "tdc"): lambda f: "as for the hammer: the blow dominates H - Ĥ",
}


def literal_why(f: Facts) -> str:
    return (f"the paper's gains as printed (f_n = {f.literal_f_n:g} Hz) are outside the sampled loop's stable range "
            "(docs/stability.md): the run limit-cycles or leaves its limits")


def beyond_paper(case: str, metric: str, f: Facts) -> str:
    """The note of a cell the paper has no figure for (`pid`, `tdc_tuned`)."""
    text = {"pid": f"the paper reports no PID figure (ref. [7]: about {f.paper_pid_gain:g} % shorter settling "
                   "than passive)",
            "tdc_tuned": "beyond the paper (targets: the paper's TDC, and passive in 10-30 Hz)"}.get(case, "")
    hz = f.peak_hz.get(case)
    if metric == "transmissibility_peak" and hz is not None and math.isfinite(hz) and hz < 1.0:
        text += (f"; its peak is in the {hz:.3g} Hz bin, below the isolation band: the height levelling's "
                 "(docs/findings.md, cost of the levelling)")
    return text


def all_notes(f: Facts) -> dict[str, str]:
    """Every note text the report can show, by a name (the notes test renders them all)."""
    out = {f"{m}/{c}": why(f) for (m, c), why in WHY.items()}
    out["tdc_literal"] = literal_why(f)
    for case in ("pid", "tdc_tuned"):
        out[f"beyond/{case}"] = beyond_paper(case, "transmissibility_peak", f)
    return out
