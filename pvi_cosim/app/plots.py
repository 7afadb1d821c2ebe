"""PNG figures of a scenario run (matplotlib, Agg backend: works on machines without a display)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pvi_cosim.analysis import spectra as analysis  # noqa: E402
from pvi_cosim.core.atomic import save_figure  # noqa: E402
from pvi_cosim.signals import disturbances  # noqa: E402

if TYPE_CHECKING:
    from pvi_cosim.core.results import ScenarioRun
    from pvi_cosim.scenario.schema import Scenario

#: Line style of each shipped case, shared by every figure.
CASE_STYLE = {"passive": dict(color="tab:red", ls=":"), "tdc": dict(color="tab:blue", ls="-"),
              "pid": dict(color="tab:green", ls="--"), "tdc_tuned": dict(color="tab:purple", ls="-."),
              "tdc_literal": dict(color="tab:orange", ls="-", alpha=0.6)}
#: Styles for the cases a figure does not know (a user's own), in the order they appear: colours the
#: shipped cases do not use, so a new case never looks like `tdc`.
OTHER_STYLES = [dict(color=c, ls=ls) for ls in ("-", "--", "-.", ":")
                for c in ("tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray", "black")]


def case_styles(cases: list[str]) -> dict[str, dict]:
    """The line style of each case of one figure: the shipped cases' own, the others from OTHER_STYLES."""
    others = [c for c in cases if c not in CASE_STYLE]
    out = {c: dict(CASE_STYLE[c]) for c in cases if c in CASE_STYLE}
    out.update({c: dict(OTHER_STYLES[i % len(OTHER_STYLES)]) for i, c in enumerate(others)})
    return out


def scenario_figures(run: ScenarioRun, scenario: Scenario, out_dir: Path) -> list[Path]:
    """Write response.png (and transmissibility.png with base motion) for the PVI (a component with
    the `plant` role), else variables.png (every recorded variable); returns the paths."""
    if not any(c.role == "plant" for c in scenario.model.components.values()):
        return [variables_figure(run, scenario, out_dir / "variables.png")]
    paths = [response_figure(run, scenario, out_dir / "response.png")]
    if disturbances.has_base_motion(scenario.model.disturbances):
        paths.append(transmissibility_figure(run, scenario, out_dir / "transmissibility.png"))
    return paths


def _plant_columns(scenario: Scenario) -> tuple[str | None, str | None]:
    """(valve voltage, payload displacement) column names of the PVI: the output that drives the plant's
    V_valve input and the plant's x_p, both through the plant's `map:`."""
    name, comp = next((n, c) for n, c in scenario.model.components.items() if c.role == "plant")
    valve_in, x_p = comp.map.get("V_valve", "V_valve"), comp.map.get("x_p", "x_p")
    valve = next((c.source for c in scenario.model.connections if c.to == f"{name}.{valve_in}"), None)
    return valve, f"{name}.{x_p}"


def _label(name: str, quantity: str, unit: str) -> str:
    return f"{quantity} {name} [{unit}]"


def response_figure(run: ScenarioRun, scenario: Scenario, path: Path) -> Path:
    """The payload's response: with a force disturbance (the hammer) a zoom on the blow (left) and on the
    settling tail (right) with the 2 % band and each case's settling instant, and below them the valve
    voltage and the payload displacement; with base motion only, the acceleration over the record."""
    sources = disturbances.build_sources(scenario.model.disturbances, scenario.where, scenario.path.parent)
    t_hit = disturbances.first_force_time(sources)
    styles = case_styles([c.name for c in run.cases])
    if t_hit is None:
        return _motion_figure(run, scenario, path, styles)
    sig = scenario.model.analysis.settling_signal
    valve, x_p = _plant_columns(scenario)
    rows = [("acc", sig)] + [(k, n) for k, n in (("valve", valve), ("x", x_p))
                              if n is not None and any(n in c.result.columns for c in run.cases)]
    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 2.6 + 2.4 * len(rows)), squeeze=False,
                             sharex="col", gridspec_kw={"width_ratios": [1, 1.6]})
    cases = [c for c in run.cases if sig in c.result.columns and len(c.result.time) > 1]
    settled = [c.metrics.get("settling_time_2pct_s") for c in cases]
    longest = max([ts for ts in settled if ts is not None], default=0.0)
    stop = max(float(c.result.time[-1]) for c in cases) - t_hit if cases else 1.0
    tail = (-0.05, min(stop, max(1.0, 1.25 * longest)))  # every settling instant, and a bit after
    blow = (-0.02, min(stop, max(0.25, 2.5 * min([ts for ts in settled if ts], default=0.1))))
    band_refs = []
    for c in cases:
        r, st = c.result, styles[c.name]
        t = r.time - t_hit
        for (kind, name), (left, right) in zip(rows, axes, strict=True):
            if name not in r.columns:
                continue
            y = np.asarray(r.columns[name], dtype=float) * (1e3 if kind == "x" else 1.0)
            for ax, (lo, hi) in ((left, blow), (right, tail)):
                sel = (t >= lo) & (t <= hi)
                ax.plot(t[sel], y[sel], lw=0.9 if kind == "acc" else 0.7, label=c.name, **st)
        after = t >= 0
        peak = float(np.max(np.abs(r.columns[sig][after]))) if after.any() else 0.0
        band_refs.append(0.02 * peak)
        ts = c.metrics.get("settling_time_2pct_s")
        if ts is not None:
            for ax in (axes[0][0], axes[0][1]):
                ax.axvline(ts, color=st.get("color", "k"), lw=0.8, ls=(0, (2, 2)), alpha=0.9)
            axes[0][1].plot([ts], [0.0], marker="v", ms=7, color=st.get("color", "k"), ls="none")
    if band_refs:
        band = max(band_refs)
        for ax in axes[0]:
            ax.axhspan(-band, band, color="0.85", zorder=0)
        # The tail's y-scale: the band and what still leaves it, not the blow.
        axes[0][1].set_ylim(-6 * band, 6 * band)
    units = {"acc": ("payload acceleration", "m/s²"), "valve": ("valve voltage", "V"),
             "x": ("payload displacement", "mm")}
    for (kind, name), (left, right) in zip(rows, axes, strict=True):
        quantity, unit = units[kind]
        left.set_ylabel(_label(name, quantity, unit), fontsize=8)
        for ax, window in ((left, blow), (right, tail)):
            ax.grid(alpha=0.3)
            ax.axvline(0.0, color="k", lw=0.6, alpha=0.5)
            ax.set_xlim(*window)
    axes[0][0].set_title("the blow", fontsize=10)
    axes[0][1].set_title("the settling tail: 2 % band (grey) and settling instants (▼, dashed)", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("time after the hammer blow [s]")
    handles = [plt.Line2D([], [], lw=1.2, **styles[c.name]) for c in cases]
    labels = [f"{c.name}: settles in {ts:.3g} s" if ts is not None else f"{c.name}: not settled"
              for c, ts in zip(cases, settled, strict=True)]
    if band_refs:
        handles.append(matplotlib.patches.Patch(color="0.85"))
        labels.append(f"2 % band ±{max(band_refs):.3g} m/s²")
    fig.suptitle(f"{scenario.name}: payload response to the hammer blow at t = {t_hit:g} s")
    fig.legend(handles, labels, loc="lower center", ncol=min(3, len(labels)), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.04 + 0.025 * ((len(labels) - 1) // 3), 1, 1))
    save_figure(fig, path)
    plt.close(fig)
    return path


def _motion_figure(run: ScenarioRun, scenario: Scenario, path: Path, styles: dict[str, dict]) -> Path:
    sig = scenario.model.analysis.settling_signal
    fig, ax = plt.subplots(figsize=(10, 4.2))
    ok_peak = 0.0  # the y-scale of the cases that ran ok: an unstable case's growth would flatten them
    for c in run.cases:
        if sig in c.result.columns:
            t, y = c.result.time, np.asarray(c.result.columns[sig], dtype=float)
            label = c.name
            if not c.result.ok and c.result.failed_at is not None:
                # up to the instant the run was declared unstable (or failed): its growth after it would
                # only flatten the other traces
                keep = t <= c.result.failed_at
                t, y = t[keep], y[keep]
                label = f"{c.name} ({c.result.status} at t = {c.result.failed_at:.4g} s; drawn up to it)"
            ax.plot(t, y, lw=0.8, label=label, **styles[c.name])
            if c.result.ok and len(y):
                ok_peak = max(ok_peak, float(np.max(np.abs(y))))
    if disturbances.has_base_motion(scenario.model.disturbances) and run.cases:
        r0 = run.cases[0].result
        if "base_acceleration" in r0.columns:
            ax.plot(r0.time, r0.columns["base_acceleration"], lw=0.6, color="k", alpha=0.5,
                    label="ground (base_acceleration)")
            ok_peak = max(ok_peak, float(np.max(np.abs(r0.columns["base_acceleration"]))))
    if ok_peak > 0 and not all(c.result.ok for c in run.cases):
        ax.set_ylim(-1.15 * ok_peak, 1.15 * ok_peak)  # a not-ok case's last samples may still be far out
    ax.set_xlabel("time [s]")
    ax.set_ylabel(_label(sig, "payload acceleration", "m/s²"))
    ax.set_title(f"{scenario.name}: payload acceleration")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def transmissibility_figure(run: ScenarioRun, scenario: Scenario, path: Path) -> Path:
    cfg = scenario.model.analysis
    styles = case_styles([c.name for c in run.cases])
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for c in run.cases:
        r = c.result
        if cfg.payload_acceleration not in r.columns or len(r.time) < 2:
            continue
        keep = r.time >= r.time[0] + cfg.transient
        fs = 1.0 / (r.time[1] - r.time[0])
        try:
            f, T = analysis.transmissibility(r.columns["base_acceleration"][keep],
                                             r.columns[cfg.payload_acceleration][keep], fs,
                                             resolution=cfg.resolution, averages=cfg.averages)
        except ValueError:
            continue
        sel = (f >= 0.4) & (f <= 50)
        ax.loglog(f[sel], np.abs(T[sel]), lw=1.0, label=c.name, **styles[c.name])
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("transmissibility |T| = |G_SP / G_SS| [1]")
    ax.set_title(f"{scenario.name}: transmissibility (Hann, {cfg.resolution:g} Hz bins)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def _column_units(scenario: Scenario, case: str, names: list[str]) -> dict[str, str | None]:
    """The unit of each recorded column: the FMU's declared unit, or a table's header unit."""
    from pvi_cosim.core.system import VarRef
    from pvi_cosim.fmi.checks import fmu_info
    from pvi_cosim.signals.table_kind import TableSource

    system = scenario.system(case)
    fmus = {c.name: c.fmu for c in system.components}
    sources = disturbances.build_sources(scenario.model.disturbances, scenario.where, scenario.path.parent)
    units: dict[str, str | None] = {}
    for name in names:
        ref = VarRef.parse(name) if "." in name else None
        unit = None
        if ref is not None and ref.component in fmus:
            var = fmu_info(fmus[ref.component]).variables.get(ref.variable)
            unit = var.unit if var is not None else None
        elif ref is not None and isinstance(sources.get(ref.component), TableSource):
            unit = sources[ref.component].table.units.get(ref.variable)
        units[name] = unit
    return units


def variables_figure(run: ScenarioRun, scenario: Scenario, path: Path) -> Path:
    """The recorded variables of every case over time, one panel per unit (a system that is not the PVI)."""
    panels: dict[str | None, list[tuple[str, str]]] = {}
    for c in run.cases:
        units = _column_units(scenario, c.name, list(c.result.columns))
        for name, unit in units.items():
            panels.setdefault(unit, []).append((c.name, name))
    rows = max(1, len(panels))
    fig, axes = plt.subplots(rows, 1, figsize=(9, 1.2 + 2.2 * rows), sharex=True, squeeze=False)
    results = {c.name: c.result for c in run.cases}
    for ax, (unit, lines) in zip(axes[:, 0], panels.items(), strict=False):
        for case, name in lines:
            r = results[case]
            values = np.asarray(r.columns[name])
            label = name if len(run.cases) == 1 else f"{case}: {name}"
            # Integer and Boolean values hold between samples: draw them as steps.
            style = {} if values.dtype.kind == "f" else {"drawstyle": "steps-post"}
            ax.plot(r.time, values.astype(float), lw=0.9, label=label, **style)
        ax.set_ylabel(f"[{unit}]" if unit else "(no unit)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1][0].set_xlabel("time [s]")
    axes[0][0].set_title(f"{scenario.name}: recorded variables")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path
