"""PNG figures of a scenario run (matplotlib, Agg backend: works on machines without a display)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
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


def _style(case: str) -> dict:
    return dict(CASE_STYLE.get(case, {}))


def scenario_figures(run: ScenarioRun, scenario: Scenario, out_dir: Path) -> list[Path]:
    """Write response.png (and transmissibility.png with base motion) for the PVI (a component with
    the `plant` role), else variables.png (every recorded variable); returns the paths."""
    if not any(c.role == "plant" for c in scenario.model.components.values()):
        return [variables_figure(run, scenario, out_dir / "variables.png")]
    paths = [response_figure(run, scenario, out_dir / "response.png")]
    if disturbances.has_base_motion(scenario.model.disturbances):
        paths.append(transmissibility_figure(run, scenario, out_dir / "transmissibility.png"))
    return paths


def response_figure(run: ScenarioRun, scenario: Scenario, path: Path) -> Path:
    sig = scenario.model.analysis.settling_signal
    sources = disturbances.build_sources(scenario.model.disturbances, scenario.where, scenario.path.parent)
    t_hit = disturbances.first_force_time(sources)
    zoom = t_hit is not None
    fig, axes = plt.subplots(2 if zoom else 1, 1, figsize=(9, 6.5 if zoom else 3.8), squeeze=False)
    ax = axes[0][0]
    for c in run.cases:
        if sig in c.result.columns:
            ax.plot(c.result.time, c.result.columns[sig], lw=0.8, label=c.name, **_style(c.name))
    if disturbances.has_base_motion(scenario.model.disturbances) and run.cases:
        r0 = run.cases[0].result
        ax.plot(r0.time, r0.columns["base_acceleration"], lw=0.6, color="k", alpha=0.5, label="base")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{sig} [m/s²]")
    ax.set_title(f"{scenario.name}: payload acceleration")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    if zoom:
        ax2 = axes[1][0]
        for c in run.cases:
            r = c.result
            if sig not in r.columns:
                continue
            sel = (r.time >= t_hit - 0.2) & (r.time <= t_hit + 5.0)
            ts = c.metrics.get("settling_time_2pct_s")
            label = f"{c.name}: 2% settling {ts:.2f} s" if ts is not None else f"{c.name}: not settled"
            ax2.plot(r.time[sel] - t_hit, r.columns[sig][sel], lw=0.9, label=label, **_style(c.name))
        ax2.set_xlabel("time after the hammer blow [s]")
        ax2.set_ylabel(f"{sig} [m/s²]")
        ax2.grid(alpha=0.3)
        ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def transmissibility_figure(run: ScenarioRun, scenario: Scenario, path: Path) -> Path:
    cfg = scenario.model.analysis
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
        ax.loglog(f[sel], np.abs(T[sel]), lw=1.0, label=c.name, **_style(c.name))
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|T| = |G_SP / G_SS|")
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
