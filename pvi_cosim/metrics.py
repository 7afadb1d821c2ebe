"""Figures of merit of one finished case, from its recorded columns (names as in metrics.json)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import analysis
from .master import RunResult
from .scenario import AnalysisModel


def _finite_or_none(x: float) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def case_metrics(result: RunResult, analysis_cfg: AnalysisModel, *, force_time: float | None,
                 has_base: bool, controller_params: dict[str, Any] | None,
                 tde_enabled: bool) -> dict[str, Any]:
    """Metrics of one case: settling time with a force disturbance, transmissibility with base
    motion, the TDE error ratio when a TDC controller ran. Non-computable values are None."""
    cols = result.columns
    t = result.time
    out: dict[str, Any] = {"status": result.status}
    if len(t) < 2:
        return out
    dt = float(t[1] - t[0])
    fs = 1.0 / dt
    if force_time is not None and analysis_cfg.settling_signal in cols:
        y = cols[analysis_cfg.settling_signal]
        out["settling_time_2pct_s"] = _finite_or_none(
            analysis.settling_time(t, y, fraction=0.02, event_time=force_time, final_value=0.0))
        after = t >= force_time
        out["peak_response"] = _finite_or_none(float(np.max(np.abs(y[after])))) if after.any() else None
    if has_base and analysis_cfg.payload_acceleration in cols and "base_acceleration" in cols:
        keep = t >= t[0] + analysis_cfg.transient
        base, payload = cols["base_acceleration"][keep], cols[analysis_cfg.payload_acceleration][keep]
        try:
            f, T = analysis.transmissibility(base, payload, fs, resolution=analysis_cfg.resolution,
                                             averages=analysis_cfg.averages)
        except ValueError as exc:
            out["transmissibility_note"] = str(exc)
        else:
            figures = analysis.transmissibility_metrics(f, T, peak_f_max=analysis_cfg.peak_f_max)
            out.update({k: _finite_or_none(v) for k, v in figures.items()})
    tde = analysis_cfg.tde
    if tde_enabled and tde is not None and tde.hhat in cols and tde.vc_prime in cols and tde.acceleration in cols:
        mbar_p = float((controller_params or {}).get(tde.mbar_p.partition(".")[2], 0.04))
        hhat = cols[tde.hhat]
        skip = max(1, int(0.05 * fs))  # the estimator's start-up samples carry no TDE yet
        try:
            H = analysis.offline_H(cols[tde.vc_prime], cols[tde.acceleration], fs, mbar_p)
            out["tde_error_ratio"] = _finite_or_none(analysis.tde_error_ratio(H[skip:], hhat[skip:]))
        except ValueError as exc:  # e.g. a run that went unstable after a few samples
            out["tde_error_ratio"] = None
            out["tde_note"] = str(exc)
    return out
