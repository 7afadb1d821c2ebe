"""Figures of a sweep: the stability/performance map over M̄' x f_n and Monte Carlo histograms."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.app.sweepfile import Sweep
from pvi_cosim.core.atomic import save_figure

#: Numeric columns that are bookkeeping, not results.
_NOT_METRICS = {"index", "wall_time_s", "sim_wall_time_s"}

_CLASSES = [  # (name, marker, colour) of the stability panel, in legend order
    ("settled", "o", "tab:green"),
    ("ok, not settled", "s", "tab:olive"),
    ("limit cycle (valve saturated)", "^", "tab:orange"),
    ("unstable", "x", "tab:red"),
    ("failed", "X", "black"),
]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def sweep_figures(sweep: Sweep, rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """Every figure that fits the sweep: `map.png` for a 2-D grid with plots.map (or grid keys
    ending in Mbar_p and f_n), `robustness.png` for a Monte Carlo sweep. Returns the paths."""
    out = []
    axes = map_axes(sweep)
    if axes is not None and any(r["status"] != "pending" for r in rows):
        out.append(stability_map(sweep, rows, out_dir / "map.png", *axes))
    if sweep.model.monte_carlo is not None and any(r["status"] != "pending" for r in rows):
        out.append(robustness_histograms(sweep, rows, out_dir / "robustness.png"))
        out.append(robustness_scatter(sweep, rows, out_dir / "robustness_scatter.png"))
    return out


def map_axes(sweep: Sweep) -> tuple[str, str, str] | None:
    m = sweep.model
    if m.plots.map is not None:
        return m.plots.map.x, m.plots.map.y, m.plots.map.metric
    xs = [k for k in m.grid if k.endswith("Mbar_p")]
    ys = [k for k in m.grid if k.endswith("f_n")]
    if xs and ys:
        return xs[0], ys[0], "settling_time_2pct_s"
    return None


def classify(row: dict[str, Any], metric: str) -> str:
    status = row.get("status")
    if status == "unstable":
        return "unstable"
    if status != "ok":
        return "failed"
    if row.get("limit_cycle"):
        return "limit cycle (valve saturated)"
    value = row.get(metric)
    if value is None or not math.isfinite(value):
        return "ok, not settled"
    return "settled"


def loop_bounds(sweep: Sweep, f_values: np.ndarray) -> dict[str, Any] | None:
    """M̄' bounds [V/(m/s³)] of the swept case's plant + TDC: the paper's 2M' (Appendix A, 0 < M̄ < 2M)
    and, per f_n in `f_values` [Hz], the exact sampled loop's stable interval (`stability_range`).
    None unless the case runs the built-in PviPlant and TdcController."""
    from pvi_cosim.analysis import stability

    system = sweep.base.system(sweep.case)
    plant = next((c for c in system.components if c.fmu.stem == "PviPlant"), None)
    ctl = next((c for c in system.components if c.fmu.stem == "TdcController"), None)
    if plant is None or ctl is None:
        return None
    defaults = stability.plant_defaults()
    pp = {k: v for k, v in plant.parameters.items() if k in defaults}
    law_fields = set(stability.TdcParams.__dataclass_fields__) - {"Mbar_p", "sample_period", "f_n"}
    lp = {k: v for k, v in ctl.parameters.items() if k in law_fields}
    period = float(ctl.parameters.get("sample_period", 0.0) or 0.0)
    L = period if period > 0 else sweep.base.model.experiment.step
    out: dict[str, Any] = {"paper_high": 2.0 * stability.plant_M_prime(pp), "L": L, "f": [], "low": [], "high": [],
                           "note": None}
    try:
        for f in f_values:
            law = {**lp, "f_n": float(f)}
            # A 60-point scan + bisection (0.2 s) instead of stability_range's 300 points (0.8 s); of
            # several stable intervals (tiny M̄' is the passive isolator) the one with the smallest
            # spectral radius at its geometric middle is the TDC operating range, as there.
            intervals = stability.stable_intervals(pp, law, L, rel_tol=1e-3, points=60)
            if not intervals:
                continue

            def middle(iv: tuple[float, float]) -> float:
                lo = iv[0] if iv[0] > 0 else iv[1] * 1e-3
                hi = iv[1] if math.isfinite(iv[1]) else iv[0] * 1e3
                return math.sqrt(lo * hi)

            low, high = min(intervals, key=lambda iv: stability.spectral_radius(middle(iv), pp, law, L))  # noqa: B023
            out["f"].append(float(f))
            out["low"].append(low)
            out["high"].append(high)
    except ValueError as exc:  # e.g. the nonlinear chamber: no linear sampled-loop model
        out["note"] = str(exc)
        out["f"], out["low"], out["high"] = [], [], []
    return out


def stability_map(sweep: Sweep, rows: list[dict[str, Any]], path: Path, xkey: str, ykey: str,
                  metric: str) -> Path:
    """Two panels over (xkey, ykey): each run's stability class, and `metric` in colour; with the
    Appendix A bound M̄ < 2M and the sampled loop's exact stable interval when x is M̄' and y f_n."""
    from matplotlib.colors import LogNorm

    plt = _pyplot()
    done = [r for r in rows if r["status"] != "pending"]
    x = np.array([float(r[xkey]) for r in done])
    y = np.array([float(r[ykey]) for r in done])
    cls = [classify(r, metric) for r in done]
    logx = sweep.model.grid[xkey].logspace is not None
    logy = sweep.model.grid[ykey].logspace is not None
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5), sharex=True, sharey=True)
    ax = axes[0]
    for name, marker, colour in _CLASSES:
        sel = np.array([c == name for c in cls])
        if sel.any():
            ax.scatter(x[sel], y[sel], marker=marker, c=colour, s=36, label=f"{name} ({int(sel.sum())})")
    ax.set_title(f"stability: {sweep.name} ({len(done)} runs)")
    ax = axes[1]
    vals = np.array([r.get(metric) if r.get(metric) is not None and c in ("settled",) else np.nan
                     for r, c in zip(done, cls, strict=True)], dtype=float)
    good = np.isfinite(vals)
    if good.any():
        positive = vals[good] > 0
        norm = LogNorm(vmin=vals[good][positive].min(), vmax=vals[good].max()) \
            if positive.all() and vals[good].max() > 3 * vals[good].min() else None
        sc = ax.scatter(x[good], y[good], c=vals[good], cmap="viridis_r", norm=norm, s=60, marker="s")
        fig.colorbar(sc, ax=ax, label=metric)
    if (~good).any():
        ax.scatter(x[~good], y[~good], marker="x", c="0.6", s=30,
                   label=f"no value / not settled ({int((~good).sum())})")
    ax.set_title(f"performance: {metric} (settled runs)")

    bounds = None
    if xkey.endswith("Mbar_p") and ykey.endswith("f_n"):
        f_lo, f_hi = float(np.min(y)), float(np.max(y))
        n_f = min(13, 3 * len(set(y.tolist())))  # ~0.2 s each
        bounds = loop_bounds(sweep, np.linspace(f_lo, f_hi, n_f) if f_hi > f_lo else np.array([f_lo]))
    for ax in axes:
        if bounds is not None:
            ax.axvline(bounds["paper_high"], color="tab:blue", ls="--", lw=1.2,
                       label=f"Appendix A: M̄ < 2M (M̄' < {bounds['paper_high']:.3g})")
            if bounds["f"]:
                ax.plot(bounds["low"], bounds["f"], color="tab:purple", lw=1.5,
                        label=f"sampled loop (L = {bounds['L'] * 1e3:g} ms): stable between")
                ax.plot(bounds["high"], bounds["f"], color="tab:purple", lw=1.5)
        ax.set_xlabel(xkey)
        ax.grid(True, lw=0.3, which="both")
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
    axes[0].set_ylabel(ykey)
    if bounds is not None and bounds["note"]:
        axes[0].text(0.01, 0.01, f"no exact bound: {bounds['note']}", transform=axes[0].transAxes, fontsize=7)
    xr = (float(np.min(x)), float(np.max(x)))
    for ax in axes:
        ax.set_xlim(xr[0] / 1.3 if logx else xr[0] - 0.05 * (xr[1] - xr[0] or 1),
                    xr[1] * 1.3 if logx else xr[1] + 0.05 * (xr[1] - xr[0] or 1))
    axes[0].legend(fontsize=7, loc="best")
    axes[1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def numeric_metrics(rows: list[dict[str, Any]], sweep: Sweep) -> list[str]:
    """Columns holding finite numbers in some row, except the varied keys and bookkeeping."""
    names: list[str] = []
    skip = set(sweep.keys) | _NOT_METRICS
    for r in rows:
        for k, v in r.items():
            if k in skip or k in names or isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if math.isfinite(v):
                names.append(k)
    return names


def robustness_histograms(sweep: Sweep, rows: list[dict[str, Any]], path: Path) -> Path:
    """A histogram per metric over the Monte Carlo runs that ended ok, with their status counts."""
    plt = _pyplot()
    metrics = sweep.model.plots.histograms or numeric_metrics(rows, sweep)
    done = [r for r in rows if r["status"] != "pending"]
    n = len(metrics) + 1
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.4 * ncols, 3.4 * nrows), squeeze=False)
    flat = axes.ravel()
    def finite(r: dict[str, Any], name: str) -> bool:
        v = r.get(name)
        return r["status"] == "ok" and isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    for ax, name in zip(flat, metrics, strict=False):
        steady = [float(r[name]) for r in done if finite(r, name) and not r.get("limit_cycle")]
        cycling = [float(r[name]) for r in done if finite(r, name) and r.get("limit_cycle")]
        vals = np.array(steady + cycling)
        if len(vals):
            edges = np.histogram_bin_edges(vals, bins=min(30, max(5, len(vals) // 3)))
            ax.hist([steady, cycling], bins=edges, stacked=True, color=["tab:blue", "tab:orange"],
                    label=["ok", "limit cycle"])
            if cycling:
                ax.legend(fontsize=7, loc="center right")
            p5, p50, p95 = np.percentile(vals, [5, 50, 95])
            ax.axvline(p50, color="k", lw=1)
            ax.set_title(f"{name}\nmedian {p50:.4g}, 5-95 % [{p5:.4g}, {p95:.4g}]", fontsize=8)
        else:
            ax.set_title(f"{name}: no finite value", fontsize=8)
        ax.set_xlabel(name, fontsize=8)
        ax.text(0.98, 0.95, f"{len(vals)}/{len(done)} runs", transform=ax.transAxes, ha="right", va="top",
                fontsize=7)
    ax = flat[len(metrics)]
    counts: dict[str, int] = {}
    for r in done:
        c = classify(r, "settling_time_2pct_s" if "settling_time_2pct_s" in r else "__none__")
        c = "ok" if c in ("settled", "ok, not settled") else c
        counts[c] = counts.get(c, 0) + 1
    ax.bar(range(len(counts)), list(counts.values()), color="tab:gray")
    ax.set_xticks(range(len(counts)), list(counts), rotation=20, fontsize=7)
    ax.set_title(f"outcome of {len(done)} draws", fontsize=8)
    for extra in flat[len(metrics) + 1:]:
        extra.axis("off")
    mc = sweep.model.monte_carlo
    varied = ", ".join(mc.vary) if mc else ""
    fig.suptitle(f"{sweep.name}: Monte Carlo (seed {mc.seed if mc else '-'}) over {varied}", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def robustness_scatter(sweep: Sweep, rows: list[dict[str, Any]], path: Path) -> Path:
    """The first histogram metric against each Monte Carlo variable, coloured by outcome: which
    deviation from nominal drives a run into a limit cycle or a failure."""
    plt = _pyplot()
    mc = sweep.model.monte_carlo
    keys = [k for k in (mc.vary if mc else {}) if any(isinstance(r.get(k), int | float) for r in rows)]
    metrics = sweep.model.plots.histograms or numeric_metrics(rows, sweep)
    metric = "settling_time_2pct_s" if "settling_time_2pct_s" in metrics else (metrics[0] if metrics else None)
    done = [r for r in rows if r["status"] != "pending"]
    ncols = min(3, max(1, len(keys)))
    nrows = max(1, math.ceil(len(keys) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.4 * ncols, 3.4 * nrows), squeeze=False)
    flat = axes.ravel()
    colours = {c: col for c, _, col in _CLASSES}

    def value(r: dict[str, Any]) -> float:
        v = r.get(metric) if metric else None
        return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan

    finite = [v for v in map(value, done) if math.isfinite(v)]
    floor = min(finite) if finite else 0.0
    for ax, key in zip(flat, keys, strict=False):
        for name, marker, _ in _CLASSES:
            sel = [r for r in done if classify(r, metric or "__none__") == name]
            if not sel:
                continue
            x = [float(r[key]) for r in sel]
            # Runs without a value (not settled, failed) sit at the lowest value of any run.
            y = [v if math.isfinite(v) else floor for v in map(value, sel)]
            ax.scatter(x, y, marker=marker, c=colours[name], s=24, label=f"{name} ({len(sel)})")
        ax.set_xlabel(key, fontsize=8)
        ax.set_ylabel(metric or "", fontsize=8)
        ax.grid(True, lw=0.3)
    if keys:
        flat[0].legend(fontsize=7, loc="best")
    for extra in flat[len(keys):]:
        extra.axis("off")
    fig.suptitle(f"{sweep.name}: {metric} against each drawn parameter ({len(done)} runs; "
                 f"runs without a value at the lowest one)", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path
