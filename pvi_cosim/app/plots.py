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
    """Write response.png (and transmissibility.png with base motion); returns the paths."""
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
