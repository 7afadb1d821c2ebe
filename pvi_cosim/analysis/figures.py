"""The paper's figures of merit as metric groups (`pvi_cosim.analysis.metrics`): settling after a
blow, seismic transmissibility, the time-delay estimation error."""

from __future__ import annotations

from typing import Any

import numpy as np

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.analysis.metric import CaseData, Metric, MetricGroup, finite_or_none


def _settling(d: CaseData) -> dict[str, Any]:
    t, y = d.result.time, d.result.columns[d.config.settling_signal]
    out: dict[str, Any] = {"settling_time_2pct_s": finite_or_none(
        analysis.settling_time(t, y, fraction=0.02, event_time=d.force_time, final_value=0.0))}
    after = t >= d.force_time
    out["peak_response"] = finite_or_none(float(np.max(np.abs(y[after])))) if after.any() else None
    return out


def _transmissibility(d: CaseData) -> dict[str, Any]:
    cols, t, cfg = d.result.columns, d.result.time, d.config
    keep = t >= t[0] + cfg.transient
    base, payload = cols["base_acceleration"][keep], cols[cfg.payload_acceleration][keep]
    try:
        f, T = analysis.transmissibility(base, payload, d.fs, resolution=cfg.resolution, averages=cfg.averages)
    except ValueError as exc:
        return {"transmissibility_note": str(exc)}
    figures = analysis.transmissibility_metrics(f, T, peak_f_max=cfg.peak_f_max)
    return {k: finite_or_none(v) for k, v in figures.items()}


def _tde_applies(d: CaseData) -> bool:
    tde, cols = d.config.tde, d.result.columns
    return d.tde_enabled and tde is not None and tde.hhat in cols and tde.vc_prime in cols \
        and tde.acceleration in cols


def _tde(d: CaseData) -> dict[str, Any]:
    tde, cols, fs = d.config.tde, d.result.columns, d.fs
    mbar_p = float((d.controller_params or {}).get(tde.mbar_p.partition(".")[2], 0.04))
    hhat = cols[tde.hhat]
    skip = max(1, int(0.05 * fs))  # the estimator's start-up samples carry no TDE yet
    try:
        H = analysis.offline_H(cols[tde.vc_prime], cols[tde.acceleration], fs, mbar_p)
        return {"tde_error_ratio": finite_or_none(analysis.tde_error_ratio(H[skip:], hhat[skip:]))}
    except ValueError as exc:  # e.g. a run that went unstable after a few samples
        return {"tde_error_ratio": None, "tde_note": str(exc)}


SETTLING = MetricGroup(
    "settling", (Metric("settling_time_2pct_s", "settle 2% [s]"), Metric("peak_response", "peak", summary=False)),
    applies=lambda d: d.force_time is not None and d.config.settling_signal in d.result.columns,
    compute=_settling)
TRANSMISSIBILITY = MetricGroup(
    "transmissibility", (Metric("transmissibility_peak", "T peak"),
                         Metric("transmissibility_peak_freq", "T peak at [Hz]", summary=False),
                         Metric("transmissibility_rms_1_10hz", "T rms 1-10"),
                         Metric("transmissibility_rms_10_30hz", "T rms 10-30")),
    applies=lambda d: d.has_base and d.config.payload_acceleration in d.result.columns
    and "base_acceleration" in d.result.columns,
    compute=_transmissibility)
TDE = MetricGroup("tde", (Metric("tde_error_ratio", "TDE err"),), applies=_tde_applies, compute=_tde)
