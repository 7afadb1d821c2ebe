"""`pvi-cosim report`: run the paper's three experiments, write report.md, report.html and
paper_comparison.json with figures mirroring the paper's Figs. 7-16.

The report runs ``scenarios/{hammer,seismic,combined}.yaml`` through the co-simulation master (the
FMUs, not the plain-Python loops), collects each case's metrics (the ones ``pvi-cosim run`` writes)
and compares them with the paper's figures of merit. The scenarios are the realistic rig (sensor
noise, 16-bit converter, levelling; docs/findings.md); ``--idealised`` runs them on the idealised
rig of before (no noise, ideal converter in seismic/combined, no levelling) for comparison.
``--quick`` shortens every run (tests, a first look); its figures are not the paper's (fewer
averages), and the report says so.
"""

from __future__ import annotations

import argparse
import base64
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import markdown  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pvi_cosim.analysis import spectra as analysis  # noqa: E402
from pvi_cosim.analysis import stability  # noqa: E402
from pvi_cosim.app import report_notes as notes  # noqa: E402
from pvi_cosim.app.plots import CASE_STYLE  # noqa: E402
from pvi_cosim.app.runner import run_scenario  # noqa: E402
from pvi_cosim.core.atomic import save_figure, write_text  # noqa: E402
from pvi_cosim.core.errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_SIMULATION_FAILED, BadInput  # noqa: E402
from pvi_cosim.core.results import CaseRun  # noqa: E402
from pvi_cosim.design import rig  # noqa: E402
from pvi_cosim.io.atomic import check_output_dir, write_json  # noqa: E402
from pvi_cosim.io.run_record import NAME as RECORD  # noqa: E402
from pvi_cosim.io.run_record import RunRecord, retire_previous, sha256  # noqa: E402
from pvi_cosim.scenario.prepare import param_value  # noqa: E402
from pvi_cosim.scenario.schema import Scenario  # noqa: E402
from pvi_cosim.signals import disturbances  # noqa: E402
from pvi_cosim.signals import sources as signals  # noqa: E402

SCENARIOS = ("hammer", "seismic", "combined")
REPORT_FILES = ("report.md", "report.html", "paper_comparison.json")
CASES = ("passive", "tdc", "pid", "tdc_tuned")
EXTRA_CASES = ("tdc_literal",)

#: (metric, scenario the simulation value comes from, key in that scenario's metrics.json)
METRICS: tuple[tuple[str, str, str], ...] = (
    ("transmissibility_peak", "seismic", "transmissibility_peak"),
    ("transmissibility_rms_1_10hz", "seismic", "transmissibility_rms_1_10hz"),
    ("transmissibility_rms_10_30hz", "seismic", "transmissibility_rms_10_30hz"),
    ("settling_time_2pct_s", "hammer", "settling_time_2pct_s"),
    ("tde_error_ratio_seismic", "seismic", "tde_error_ratio"),
    ("tde_error_ratio_hammer", "hammer", "tde_error_ratio"),
    ("tde_error_ratio_combined", "combined", "tde_error_ratio"),
)

#: The paper's figures (Table 3, section 4.2.2, section 4.3). TDC rows are the paper's TDC.
PAPER: dict[tuple[str, str], float] = {
    ("transmissibility_peak", "passive"): 9.8406,
    ("transmissibility_peak", "tdc"): 0.1932,
    ("transmissibility_rms_1_10hz", "passive"): 2.8345,
    ("transmissibility_rms_1_10hz", "tdc"): 0.1291,
    ("transmissibility_rms_10_30hz", "passive"): 0.0445,
    ("transmissibility_rms_10_30hz", "tdc"): 0.0618,
    ("settling_time_2pct_s", "passive"): 3.10,
    ("settling_time_2pct_s", "tdc"): 0.99,
    ("tde_error_ratio_seismic", "tdc"): 0.031,
    ("tde_error_ratio_hammer", "tdc"): 0.050,
    ("tde_error_ratio_combined", "tdc"): 0.047,
}
# The paper's literal reading is compared against the same figures as the adopted one.
PAPER.update({(m, "tdc_literal"): v for (m, c), v in list(PAPER.items()) if c == "tdc"})

#: The paper's section 1 on ref. [7]: "about 65 percent improvement of the settling time" with a PID.
PAPER_PID_GAIN = 65.0


@dataclass
class Report:
    out: Path
    quick: bool
    idealised: bool = False
    runs: dict[str, dict[str, CaseRun]] = field(default_factory=dict)
    scenarios: dict[str, Scenario] = field(default_factory=dict)
    figures: list[tuple[str, Path]] = field(default_factory=list)
    rows: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    _tde: dict[tuple[str, str], dict[str, np.ndarray] | None] = field(default_factory=dict, repr=False)
    _facts: notes.Facts | None = field(default=None, repr=False)

    @property
    def facts(self) -> notes.Facts:
        """The numbers the notes quote, computed once (`report_notes`)."""
        if self._facts is None:
            self._facts = report_facts(self)
        return self._facts

    @property
    def status(self) -> str:
        statuses = {cr.result.status for cases in self.runs.values() for cr in cases.values()}
        return "interrupted" if "interrupted" in statuses else "ok"


QUICK = {
    "hammer": ["experiment.stop=3.0"],
    "seismic": ["experiment.stop=25.0", "analysis.transient=5.0", "analysis.averages=null"],
    "combined": ["experiment.stop=25.0", "analysis.transient=5.0", "analysis.averages=null"],
}


def run_all(scenario_dir: Path, out: Path, *, quick: bool = False, progress: bool = True,
            cases: Sequence[str] | None = None, idealised: bool = False) -> Report:
    """Run the three scenarios (all their cases, or ``cases``) and write the report into ``out``;
    ``idealised``: on the idealised rig (:func:`pvi_cosim.design.rig.idealised_overrides`)."""
    t0 = time.perf_counter()
    rep = Report(out, quick, idealised)
    loaded = {}
    for name in SCENARIOS:
        path = scenario_dir / f"{name}.yaml"
        if not path.is_file():
            raise BadInput(f"{path}: scenario file not found (the report needs {', '.join(SCENARIOS)})")
        sets = (QUICK[name] if quick else []) + (rig.idealised_overrides(name) if idealised else [])
        loaded[name] = Scenario.load(path, sets)
    check_output_dir(out, REPORT_FILES)
    previous = retire_previous(out, [*REPORT_FILES, *figure_files()])
    record = RunRecord("report", out, options={"quick": quick, "idealised": idealised, "cases": cases},
                       scenarios={name: {"file": str(sc.path.resolve()), "sha256": sha256(sc.path),
                                         "overrides": sc.overrides, "record": f"runs/{name}/{RECORD}"}
                                  for name, sc in loaded.items()},
                       previous=None if previous is None else previous.name + "/")
    record.write()
    status = "running"
    try:
        for name, sc in loaded.items():
            wanted = [c for c in sc.cases if cases is None or c in cases]
            run = run_scenario(sc, out / "runs" / name, cases=wanted, progress=progress, plots=False,
                               command="report")
            rep.scenarios[name] = sc
            rep.runs[name] = {cr.name: cr for cr in run.cases}
            for cr in run.cases:
                record.case(f"{name}/{cr.name}", status=cr.result.status, expect=cr.expect)
            record.write()
            if run.status == "interrupted":
                break
        rep.rows = comparison_rows(rep.runs)
        write_json(out / "paper_comparison.json", rep.rows)  # type: ignore[arg-type]
        rep.figures = make_figures(rep)
        rep.wall_s = time.perf_counter() - t0
        record.add_files([out / "paper_comparison.json", *(p for _, p in rep.figures), *write_documents(rep)])
        status = rep.status
    finally:
        record.finish(status if status != "running" else "failed")
    return rep


def comparison_rows(runs: dict[str, dict[str, CaseRun]]) -> list[dict[str, Any]]:
    """Rows {metric, case, paper, simulation} for every metric and case (None where not available)."""
    rows = []
    case_names = list(CASES) + [c for c in EXTRA_CASES if any(c in r for r in runs.values())]
    for metric, scen, key in METRICS:
        for case in case_names:
            cr = runs.get(scen, {}).get(case)
            value = cr.metrics.get(key) if cr is not None else None
            rows.append({"metric": metric, "case": case, "paper": PAPER.get((metric, case)),
                         "simulation": None if value is None else float(value)})
    return rows


# ---------------------------------------------------------------------------------------------
# Figures


def _cols(rep: Report, scen: str, case: str) -> dict[str, np.ndarray] | None:
    cr = rep.runs.get(scen, {}).get(case)
    if cr is None or len(cr.result.time) < 2:
        return None
    return {"time": cr.result.time, **cr.result.columns}


def _cases(rep: Report, scen: str) -> list[str]:
    return [c for c in CASES if c in rep.runs.get(scen, {})]




def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def fig7(rep: Report, path: Path) -> Path | None:
    """1/3-octave velocity spectra of the ground and the payload against the VC curves."""
    sc = rep.scenarios.get("seismic")
    cases = _cases(rep, "seismic")
    if sc is None or not cases:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.5))
    skip = sc.model.analysis.transient
    for i, case in enumerate(cases):
        c = _cols(rep, "seismic", case)
        if c is None or "plant.v_p" not in c:
            continue
        keep = c["time"] >= c["time"][0] + skip
        fs = 1.0 / float(c["time"][1] - c["time"][0])
        if i == 0 and "base_velocity" in c:
            fc, lv = analysis.third_octave_levels(c["base_velocity"][keep], fs, 1.0, 100.0)
            ax.loglog(fc, lv * 1e6, "k-o", ms=3, label="ground")
        fc, lv = analysis.third_octave_levels(c["plant.v_p"][keep], fs, 1.0, 100.0)
        ax.loglog(fc, lv * 1e6, marker=".", label=f"payload, {case}", **CASE_STYLE.get(case, {}))
    fc = analysis.third_octave_centers(1.0, 100.0)
    for name in ("VC-A", "VC-B", "VC-C", "VC-D", "VC-E"):
        curve = signals.vc_curve(name, fc) * 1e6
        ax.loglog(fc, curve, color="0.6", lw=0.8)
        last = np.flatnonzero(np.isfinite(curve))
        if last.size:  # the curve's name at its right end (the curves stop short of the last band)
            k = int(last[-1])
            ax.text(fc[k] * 1.05, curve[k], name, fontsize=7, color="0.3", va="center")
    ax.set(xlabel="1/3-octave band centre [Hz]", ylabel="rms velocity [µm/s]",
           title="Fig. 7: 1/3-octave spectra (seismic) against the BBN VC curves")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def _transmissibility(rep: Report, case: str) -> tuple[np.ndarray, np.ndarray] | None:
    sc = rep.scenarios["seismic"]
    c = _cols(rep, "seismic", case)
    a = sc.model.analysis
    if c is None or a.payload_acceleration not in c or "base_acceleration" not in c:
        return None
    keep = c["time"] >= c["time"][0] + a.transient
    fs = 1.0 / float(c["time"][1] - c["time"][0])
    try:
        return analysis.transmissibility(c["base_acceleration"][keep], c[a.payload_acceleration][keep], fs,
                                         resolution=a.resolution, averages=a.averages)
    except ValueError:
        return None


def fig8(rep: Report, path: Path) -> Path | None:
    """Transmissibility |T| (eq. 27), linear and log."""
    if "seismic" not in rep.scenarios:
        return None
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    drawn = False
    for case in _cases(rep, "seismic"):
        ft = _transmissibility(rep, case)
        if ft is None:
            continue
        f, T = ft
        sel = (f > 0) & (f <= 50)
        ax1.plot(f[sel], np.abs(T[sel]), label=case, **CASE_STYLE.get(case, {}))
        ax2.loglog(f[sel], np.abs(T[sel]), label=case, **CASE_STYLE.get(case, {}))
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    ax1.set(xlabel="frequency [Hz]", ylabel="|T|", title="Fig. 8(a): transmissibility, linear")
    ax2.set(xlabel="frequency [Hz]", ylabel="|T|", title="Fig. 8(b): transmissibility, log")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def _time_figure(rep: Report, scen: str, path: Path, title: str, windows: Sequence[tuple[float, float]],
                 base: bool, event: float | None = None) -> Path | None:
    """Payload acceleration (and the ground's with `base`) in each time window; with `event` (a blow's
    time) the 2 % settling band of each case's peak after it and each case's settling instant."""
    cases = _cases(rep, scen)
    if not cases:
        return None
    fig, axes = plt.subplots(len(windows), 1, figsize=(10, 3.2 * len(windows)), squeeze=False)
    for ax, (lo, hi) in zip(axes[:, 0], windows, strict=True):
        band = 0.0
        for i, case in enumerate(cases):
            c = _cols(rep, scen, case)
            if c is None or "plant.a_p" not in c:
                continue
            sel = (c["time"] >= lo) & (c["time"] <= hi)
            if base and i == 0 and "base_acceleration" in c:
                ax.plot(c["time"][sel], c["base_acceleration"][sel], color="k", lw=0.6, ls="-.",
                        label="ground (base) acceleration")
            style = CASE_STYLE.get(case, {})
            ax.plot(c["time"][sel], c["plant.a_p"][sel], lw=0.8, label=f"payload, {case}", **style)
            if event is not None:
                cr = rep.runs[scen][case]
                after = c["time"] >= event
                if after.any():
                    band = max(band, 0.02 * float(np.max(np.abs(c["plant.a_p"][after]))))
                ts = cr.metrics.get("settling_time_2pct_s")
                if ts is not None and lo <= event + ts <= hi:
                    ax.axvline(event + ts, lw=0.8, ls=(0, (2, 2)), color=style.get("color", "k"),
                               label=f"{case} settled: {ts:.3g} s after the blow")
        zoom = ""
        if band > 0:
            ax.axhspan(-band, band, color="0.85", zorder=0, label=f"2 % band ±{band:.3g} m/s²")
            if ax is axes[0, 0] and len(windows) > 1:
                ax.set_ylim(-8 * band, 8 * band)  # the settling tail; the blow itself in the next panel
                zoom = ", y zoomed to the band"
        what = "payload and ground acceleration" if base else "payload acceleration"
        ax.set(xlabel="time [s]", ylabel=f"{what} [m/s²]", title=f"{title} ({lo:g}-{hi:g} s{zoom})")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    return _save(fig, path)


def _stop(rep: Report, scen: str) -> float:
    return rep.scenarios[scen].model.experiment.stop


def fig9(rep: Report, path: Path) -> Path | None:
    if "seismic" not in rep.scenarios:
        return None
    stop = _stop(rep, "seismic")
    zoom = (27.0, 28.0) if stop >= 28.0 else (stop - 1.0, stop)
    return _time_figure(rep, "seismic", path, "Fig. 9: seismic, time response", [(0.0, min(50.0, stop)), zoom],
                        base=True)


def _force_time(rep: Report, scen: str) -> float:
    sc = rep.scenarios[scen]
    t0 = disturbances.first_force_time(disturbances.build_sources(sc.model.disturbances, sc.where, sc.path.parent))
    return 0.0 if t0 is None else t0


def fig10(rep: Report, path: Path) -> Path | None:
    if "hammer" not in rep.scenarios:
        return None
    t0 = _force_time(rep, "hammer")
    return _time_figure(rep, "hammer", path, "Fig. 10: hammer blow, time response",
                        [(t0 - 0.2, min(_stop(rep, "hammer"), t0 + 4.0)), (t0 - 0.02, t0 + 0.4)], base=False,
                        event=t0)


def fig11(rep: Report, path: Path) -> Path | None:
    """PSD of the payload acceleration after the blow."""
    cases = _cases(rep, "hammer")
    if not cases:
        return None
    fig, ax = plt.subplots(figsize=(7, 4))
    for case in cases:
        c = _cols(rep, "hammer", case)
        if c is None:
            continue
        fs = 1.0 / float(c["time"][1] - c["time"][0])
        x = c["plant.a_p"]
        res = max(0.25, fs / len(x) * 1.01)
        f, p = analysis.psd(x, fs, res)
        sel = (f > 0) & (f <= 100)
        ax.semilogy(f[sel], p[sel], label=case, **CASE_STYLE.get(case, {}))
    ax.set(xlabel="frequency [Hz]", ylabel="PSD of a_p [(m/s²)²/Hz]", title="Fig. 11: hammer blow, PSD")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def fig12(rep: Report, path: Path) -> Path | None:
    if "combined" not in rep.scenarios:
        return None
    t0 = _force_time(rep, "combined")
    stop = _stop(rep, "combined")
    return _time_figure(rep, "combined", path, "Fig. 12: seismic + hammer, time response",
                        [(0.0, stop), (t0 - 0.5, min(stop, t0 + 3.0))], base=True)


def tde_signals(rep: Report, scen: str, case: str = "tdc") -> dict[str, np.ndarray] | None:
    """t, H (eq. 30, off line), Hhat (recorded), as ``pvi-cosim run`` computes the TDE error.

    Computed once per scenario and case: the figures and the table's notes share it."""
    if (scen, case) not in rep._tde:
        rep._tde[scen, case] = _tde_signals(rep, scen, case)
    return rep._tde[scen, case]


def _tde_signals(rep: Report, scen: str, case: str) -> dict[str, np.ndarray] | None:
    sc = rep.scenarios.get(scen)
    c = _cols(rep, scen, case)
    if sc is None or c is None or sc.model.analysis.tde is None:
        return None
    tde = sc.model.analysis.tde
    if tde.hhat not in c or tde.vc_prime not in c or tde.acceleration not in c:
        return None
    fs = 1.0 / float(c["time"][1] - c["time"][0])
    mbar_p = float(param_value(sc.system(case), tde.mbar_p, 0.04))  # as the runner's metrics take it
    H = analysis.offline_H(c[tde.vc_prime], c[tde.acceleration], fs, mbar_p)
    return {"time": c["time"], "H": H, "Hhat": c[tde.hhat], "v_base": c.get("base_velocity")}


BLOW_WINDOW = 0.02  # s after a hammer blow in which the TDE error is concentrated


def tde_split(rep: Report, scen: str, case: str) -> tuple[float, float] | None:
    """TDE error ratio inside [blow, blow + BLOW_WINDOW] and over the rest (after the start-up)."""
    s = tde_signals(rep, scen, case)
    if s is None:
        return None
    t, e, H = s["time"], s["H"] - s["Hhat"], s["H"]
    t0 = _force_time(rep, scen)
    # The off-line differentiator is centred (Savitzky-Golay, 11 samples): H feels the blow 5 samples early.
    lead = 6 * float(t[1] - t[0])
    inside = (t >= t0 - lead) & (t < t0 + BLOW_WINDOW)
    rest = ~inside & (t >= t[0] + 0.05)
    if not inside.any() or not rest.any():
        return None

    def ratio(sel: np.ndarray) -> float:
        return float(np.sqrt(np.mean(e[sel] ** 2) / np.mean(H[sel] ** 2)))

    return ratio(inside), ratio(rest)


def _tde_figure(rep: Report, scen: str, path: Path, title: str, d_seismic: bool) -> Path | None:
    s = tde_signals(rep, scen)
    if s is None:
        return None
    t, H, Hhat = s["time"], s["H"], s["Hhat"]
    n = 3 if d_seismic and s["v_base"] is not None else 2
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.8 * n), sharex=True)
    axes[0].plot(t, H, "k--", lw=0.7, label="H (off line, eq. 30)")
    axes[0].plot(t, H - Hhat, "b-", lw=0.7, label="H - Ĥ")
    axes[1].plot(t, Hhat, "r:", lw=0.8, label="Ĥ (controller, eq. 29)")
    axes[1].plot(t, H - Hhat, "b-", lw=0.7, label="H - Ĥ")
    if n == 3:
        # eq. (31): d_seismic = -(M/(K m_p)) (n A_p^2 P0 / V_t) dv_b = -M' B v_b  [V]
        d = -stability.plant_M_prime() * stability.plant_B() * s["v_base"]
        axes[2].plot(t, H - d, "b:", lw=0.7, label="H - d_seismic")
        axes[2].plot(t, d, "r-", lw=0.7, label="d_seismic (eq. 31)")
    # H and Ĥ are in the controller's units: the filtered valve voltage V_c' of eq. (23) [V].
    labels = ["H and H - Ĥ [V]", "Ĥ and H - Ĥ [V]", "H - d_seismic, d_seismic [V]"]
    for ax, label in zip(axes, labels, strict=False):
        ax.set_ylabel(f"TDE: {label}", fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title)
    return _save(fig, path)


def make_figures(rep: Report) -> list[tuple[str, Path]]:
    """Every figure that the runs allow; returns (caption, path) pairs."""
    figures = []
    for name, caption, make in _plan(rep):
        path = make(rep.out / name)
        if path is not None:
            figures.append((caption, Path(path)))
    return figures


def figure_files() -> list[str]:
    """The file names of the report's figures (an earlier report's move into previous/)."""
    return [name for name, _, _ in _plan(None)]


def _plan(rep: Any) -> list[tuple[str, str, Callable[[Path], Path | None]]]:
    """(file name, caption, maker) of every figure; the makers read `rep` only when called."""
    return [
        ("fig07_third_octave.png", "Fig. 7: 1/3-octave spectra of ground and payload velocity, VC curves",
         lambda p: fig7(rep, p)),
        ("fig08_transmissibility.png", "Fig. 8: transmissibility (eq. 27), linear and log", lambda p: fig8(rep, p)),
        ("fig09_seismic_time.png", "Fig. 9: seismic time response", lambda p: fig9(rep, p)),
        ("fig10_hammer_time.png", "Fig. 10: hammer blow time response", lambda p: fig10(rep, p)),
        ("fig11_hammer_psd.png", "Fig. 11: PSD of the hammer response", lambda p: fig11(rep, p)),
        ("fig12_combined_time.png", "Fig. 12: seismic + hammer time response", lambda p: fig12(rep, p)),
        ("fig13_tde_seismic.png", "Fig. 13: TDE, seismic (H, H - Ĥ, d_seismic)",
         lambda p: _tde_figure(rep, "seismic", p, "Fig. 13: TDE under seismic vibration (tdc)", True)),
        ("fig14_tde_hammer.png", "Fig. 14: TDE, hammer (H, Ĥ, H - Ĥ)",
         lambda p: _tde_figure(rep, "hammer", p, "Fig. 14: TDE under the hammer blow (tdc)", False)),
        ("fig15_tde_combined.png", "Fig. 15: TDE, seismic + hammer",
         lambda p: _tde_figure(rep, "combined", p, "Fig. 15: TDE, seismic + hammer (tdc)", False)),
        ("fig16_nyquist.png", "Fig. 16: Nyquist plot of g(jω), eq. (34), for M̄ = 0.5M ... 2.2M",
         lambda p: stability.nyquist_figure(p)),
    ]


# ---------------------------------------------------------------------------------------------
# Documents


def _fmt(x: float | None) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.4g}"


def _paper(x: float | None) -> str:
    """A paper's figure as printed there (every digit it gives: 9.8406, not 9.841)."""
    return "—" if x is None else f"{x:g}"


def _diff(paper: float | None, sim: float | None) -> float | None:
    if paper is None or sim is None or paper == 0:
        return None
    return 100.0 * (sim - paper) / paper


def _scenario_of(metric: str) -> str:
    return next(s for m, s, _ in METRICS if m == metric)


def _ended(cr: CaseRun) -> str:
    """'unstable at t = 1.03 s' for a run that did not end ok ('' for one that did)."""
    if cr.result.status == "ok":
        return ""
    t = cr.result.failed_at
    return cr.result.status + ("" if t is None else f" at t = {t:.4g} s")


def _message(cr: CaseRun) -> str:
    """The run's message without the status word it starts with (the status is printed beside it)."""
    msg = str(cr.metrics.get("message", "") or "")
    for prefix in (f"{cr.result.status} run: ", "unstable run: ", "run failed: "):
        if msg.startswith(prefix):
            return msg[len(prefix):]
    return msg


def report_facts(rep: Report) -> notes.Facts:
    """`report_notes.Facts` of this report: the scenarios as run, the sampled loop, the runs' metrics."""
    nan = math.nan
    ham = rep.scenarios.get("hammer")
    seis = rep.scenarios.get("seismic")
    tdc = ham.system("tdc").component("controller").parameters if ham is not None and "tdc" in ham.cases else {}
    lit = (ham.system("tdc_literal").component("controller").parameters
           if ham is not None and "tdc_literal" in ham.cases else {})
    modes = notes.loop_facts(tdc) if tdc else {"real_pole": nan, "pair_hz": nan, "pair_zeta": nan}
    width = nan
    if ham is not None:
        sources = disturbances.build_sources(ham.model.disturbances, ham.where, ham.path.parent)
        blows = [src for src in sources.values() if isinstance(src, signals.Hammer)]
        width = float(blows[0].width) if blows else nan
    step = ham.model.experiment.step if ham is not None else nan
    peak_hz = {case: float(cr.metrics["transmissibility_peak_freq"])
               for case, cr in rep.runs.get("seismic", {}).items()
               if cr.metrics.get("transmissibility_peak_freq") is not None}
    return notes.Facts(
        mbar_p=float(tdc.get("Mbar_p", nan)), zeta=float(tdc.get("zeta", nan)), f_n=float(tdc.get("f_n", nan)),
        literal_f_n=float(lit.get("f_n", nan)), real_pole=modes["real_pole"], pair_hz=modes["pair_hz"],
        pair_zeta=modes["pair_zeta"], resolution=float(seis.model.analysis.resolution) if seis else nan,
        blow_ms=1e3 * width, blow_samples=round(width / step) if math.isfinite(width) else 0,
        paper_settling_passive=PAPER[("settling_time_2pct_s", "passive")], paper_pid_gain=PAPER_PID_GAIN,
        seed_peaks=notes.passive_seed_peaks(), peak_hz=peak_hz)


def _note(row: dict[str, Any], rep: Report) -> str:
    metric, case = row["metric"], row["case"]
    scen = _scenario_of(metric)
    cr = rep.runs.get(scen, {}).get(case)
    if cr is None:
        return "not run"
    if cr.result.status != "ok":
        # The cell says how the run ended and the run-status table gives its message; the note
        # says why, once for all the case's cells.
        return notes.literal_why(rep.facts) if case == "tdc_literal" else f"{scen} run {_ended(cr)}: {_message(cr)}"
    d = _diff(row["paper"], row["simulation"])
    if row["paper"] is None:
        return notes.beyond_paper(case, metric, rep.facts)
    if d is None:
        return "not computable from this run"
    if abs(d) <= 10.0:
        return "agrees within 10 %"
    why = notes.WHY[metric, case](rep.facts) if (metric, case) in notes.WHY else (
        notes.literal_why(rep.facts) if case == "tdc_literal" else "")
    if metric in ("tde_error_ratio_hammer", "tde_error_ratio_combined") and case != "tdc_literal":
        split = tde_split(rep, scen, case)
        if split is not None:
            why += (f"; measured: {split[0]:.3g} from 6 ms before to {1e3 * BLOW_WINDOW:g} ms after the blow, "
                    f"{split[1]:.3g} over the rest of the record")
    return why


def _stability_lines(rep: Report) -> list[str]:
    lines = []
    m_prime = stability.plant_M_prime()
    for case in ("tdc", "tdc_literal", "tdc_tuned"):
        sc = rep.scenarios.get("hammer")
        if sc is None or case not in sc.cases:
            continue
        p = sc.system(case).component("controller").parameters
        law = {k: p[k] for k in ("zeta", "f_n") if k in p}
        mbar = float(p.get("Mbar_p", 0.04))
        low, high = stability.stability_range(None, law, 1e-3, rel_tol=1e-4)
        inside = low < mbar < high
        margin = (f"{20 * math.log10(high / mbar):.1f} dB below the upper end"
                  + (f", {20 * math.log10(mbar / low):.1f} dB above the lower end" if low > 0 else ", no lower end")
                  if inside else "OUTSIDE the stable range")
        lines.append(f"`{case}` (M̄' = {mbar:g}, ζ = {law.get('zeta', 1.0):g}, f_n = {law.get('f_n', 22.0):g} Hz): "
                     f"sampled loop stable for {low:.4g} < M̄' < {high:.4g} V/(m/s³) "
                     f"(M̄/M {low / m_prime:.3g}-{high / m_prime:.3g}); {margin}.")
    return lines


def _signed(x: float, digits: int) -> str:
    """x to `digits` decimals without a minus sign on zero ("-0.00" reads as a negative margin)."""
    return f"{round(x, digits) + 0.0:.{digits}f}"


def _pct(d: float) -> str:
    """A difference in per cent: whole per cents, one decimal below 1 % (never "-0 %")."""
    if abs(d) < 0.05:
        return "±0 %"
    return f"{d:+.1f} %" if abs(d) < 1 else f"{d:+.0f} %"


def _mode_text(rep: Report) -> str:
    """How long the runs were, read from the scenarios as run."""
    parts = []
    for name, sc in rep.scenarios.items():
        exp, a = sc.model.experiment, sc.model.analysis
        text = f"{name} {exp.stop:g} s"
        if disturbances.has_base_motion(sc.model.disturbances):
            span = exp.stop - exp.start - a.transient
            if a.averages:
                text += f" ({a.transient:g} s transient + {a.averages} averages of {span / a.averages:g} s)"
            else:
                text += f" ({a.transient:g} s transient, every {1 / a.resolution:g} s segment averaged)"
        parts.append(text)
    runs = ", ".join(parts)
    if rep.quick:
        return f"QUICK mode: shortened runs ({runs}): the figures are NOT comparable with the paper's."
    return f"Full runs: {runs}."


def _cases_text(rep: Report) -> str:
    f = rep.facts
    return ("`passive` (controller off), "
            f"`tdc` (the paper's gains M̄' = {f.mbar_p:g}, ζ = {f.zeta:g}, ω_n = {f.omega_n:.3g} rad/s: the adopted "
            "reading of eq. (24), see docs/findings.md), "
            f"`tdc_literal` (f_n = {f.literal_f_n:g} Hz, as printed), `pid` (tuned baseline, docs/pid.md), "
            "`tdc_tuned` (beyond the paper, `pvi-cosim tune-tdc`).")


def _blocks(rep: Report) -> list[tuple[str, Any]]:
    """Document content as blocks, rendered to both Markdown and HTML."""
    b: list[tuple[str, Any]] = [("h1", "pvi-cosim: reproduction of the PVI-TDC paper")]
    b.append(("p", f"{_mode_text(rep)} Wall time {rep.wall_s:.0f} s. Cases: {_cases_text(rep)}"))
    b.append(("h2", "Paper vs simulation"))
    header, body, note_list = matrix(rep)
    b.append(("table", (header, body)))
    b.append(("p", "Cells: simulation, with the difference to the paper's figure in brackets where the paper has "
                   "one (TDC columns against the paper's TDC). A run that did not end ok shows how it ended "
                   "instead of numbers. [n] refers to the notes below."))
    b.append(("h2", "Notes"))
    for i, (text, cells) in enumerate(note_list, 1):
        b.append(("li", f"[{i}] {text} ({', '.join(cells)})"))
    b.append(("h2", "Run status"))
    status = [[scen, case, _ended(cr) or "ok", _message(cr)]
              for scen, cases in rep.runs.items() for case, cr in cases.items()]
    b.append(("table", (["scenario", "case", "status", "message"], status)))
    b.append(("h2", "Stability (Appendix A and the sampled loop)"))
    b.append(("p", "The paper's bound is 0 < M̄ < 2M with gain margin -20 log|1 - M̄/M|; the exact sampled loop "
                   "(valve, ZOH, leaky integrator, backward differences; pvi_cosim/stability.py) is narrower:"))
    for line in _stability_lines(rep):
        b.append(("li", line))
    gm = ", ".join(f"{r:g}M: {_signed(float(stability.gain_margin_db(r)), 2)} dB"
                   for r in (0.5, 0.8, 1.3, 1.9, 2.0, 2.2))
    b.append(("p", f"Paper's gain margins: {gm}."))
    b.append(("h2", "Figures"))
    for caption, path in rep.figures:
        b.append(("figure", (caption, path)))
    return b


LABELS = {
    "transmissibility_peak": "T peak (0.2 Hz bins)",
    "transmissibility_rms_1_10hz": "RMS |T| 1-10 Hz",
    "transmissibility_rms_10_30hz": "RMS |T| 10-30 Hz",
    "settling_time_2pct_s": "2 % settling, hammer [s]",
    "tde_error_ratio_seismic": "TDE error, seismic",
    "tde_error_ratio_hammer": "TDE error, hammer",
    "tde_error_ratio_combined": "TDE error, combined",
}


def matrix(rep: Report) -> tuple[list[str], list[list[str]], list[tuple[str, list[str]]]]:
    """The compact comparison: one row per figure, the paper's passive and TDC values beside the cases;
    returns (header, rows, notes), each note once with the cells it belongs to."""
    cases = [c for c in (*CASES, *EXTRA_CASES) if any(r["case"] == c for r in rep.rows)]
    order = ["passive", "tdc", "tdc_literal", "pid", "tdc_tuned"]
    cases.sort(key=lambda c: order.index(c) if c in order else len(order))
    header = ["figure", "paper passive", *(["passive"] if "passive" in cases else []), "paper TDC",
              *[c for c in cases if c != "passive"]]
    by_key = {(r["metric"], r["case"]): r for r in rep.rows}
    notes: dict[str, list[str]] = {}
    body = []
    for metric, _scen, _key in METRICS:
        label = LABELS.get(metric, metric)

        def cell(case: str, metric: str = metric, label: str = label) -> str:
            row = by_key.get((metric, case))
            return "" if row is None else _cell(row, rep, notes, f"{label} / {case}")

        cells = [label, _paper(PAPER.get((metric, "passive"))), *([cell("passive")] if "passive" in cases else []),
                 _paper(PAPER.get((metric, "tdc"))), *[cell(c) for c in cases if c != "passive"]]
        body.append(cells)
    return header, body, [(text, _compact(where)) for text, where in notes.items()]


def _compact(cells: list[str]) -> list[str]:
    """'every `pid` cell' instead of the list of all of them."""
    out, done = [], set()
    for cell in cells:
        case = cell.rsplit(" / ", 1)[1]
        if sum(c.endswith(f" / {case}") for c in cells) == len(METRICS):
            if case not in done:
                out.append(f"every `{case}` cell")
                done.add(case)
        else:
            out.append(cell)
    return out


def _cell(row: dict[str, Any], rep: Report, notes: dict[str, list[str]], where: str) -> str:
    cr = rep.runs.get(_scenario_of(row["metric"]), {}).get(row["case"])
    text = _note(row, rep)
    ref = ""
    if text and text != "agrees within 10 %":
        notes.setdefault(text, []).append(where)
        ref = f" [{list(notes).index(text) + 1}]"
    if cr is not None and cr.result.status != "ok":
        return _ended(cr) + ref
    if row["simulation"] is None:
        return "—" + ref
    d = _diff(row["paper"], row["simulation"])
    return _fmt(row["simulation"]) + ("" if d is None else f" ({_pct(d)})") + ref


def _md_cell(x: str) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks: list[tuple[str, Any]], embed: bool = False) -> str:
    """The report as Markdown; ``embed``: figures as base64 PNG data URIs (a self-contained page)."""
    out: list[str] = []
    prev = None
    for kind, val in blocks:
        if (kind == "li") != (prev == "li") and prev is not None:
            out.append("")  # a list is a block of its own: blank lines around it
        prev = kind
        if kind == "h1":
            out.append(f"# {val}\n")
        elif kind == "h2":
            out.append(f"## {val}\n")
        elif kind == "p":
            out.append(f"{val}\n")
        elif kind == "li":
            out.append(f"- {val}")
        elif kind == "table":
            header, body = val
            out.append("| " + " | ".join(header) + " |")
            out.append("|" + "---|" * len(header))
            out.extend("| " + " | ".join(_md_cell(c) for c in row) + " |" for row in body)
            out.append("")
        elif kind == "figure":
            caption, path = val
            src = ("data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")
                   if embed else path.name)
            out.append(f"![{caption}]({src})\n\n*{caption}*\n")
    return "\n".join(out) + "\n"


STYLE = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:0 1em}table{border-collapse:collapse;"
         "font-size:13px}td,th{border:1px solid #ccc;padding:3px 6px;vertical-align:top}"
         "code{background:#f3f3f3;padding:0 2px}img{max-width:100%}")


def render_html(blocks: list[tuple[str, Any]]) -> str:
    """A self-contained page: the Markdown rendered by the `markdown` library, figures embedded."""
    body = markdown.markdown(render_markdown(blocks, embed=True), extensions=["tables"])
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>pvi-cosim report</title>"
            f"<style>{STYLE}</style></head><body>\n{body}\n</body></html>\n")


def write_documents(rep: Report) -> tuple[Path, Path]:
    blocks = _blocks(rep)
    md = rep.out / "report.md"
    page = rep.out / "report.html"
    write_text(md, render_markdown(blocks))
    write_text(page, render_html(blocks))
    return md, page


def main(argv: Sequence[str] | None = None) -> int:
    """``pvi-cosim report``: returns the exit status (0 written, also with unstable cases, which the report
    lists; 1 a case failed with an FMU error; 130 interrupted)."""
    parser = argparse.ArgumentParser(prog="pvi-cosim report", description="Run the paper's experiments and write "
                                     "report.md, report.html and paper_comparison.json.")
    parser.add_argument("--out", default="results/report", metavar="DIR", help="output folder (default %(default)s)")
    parser.add_argument("--scenarios", default="scenarios", metavar="DIR",
                        help="folder with hammer.yaml, seismic.yaml, combined.yaml (default %(default)s)")
    parser.add_argument("--quick", action="store_true", help="short runs (not comparable with the paper)")
    parser.add_argument("--idealised", action="store_true",
                        help="the idealised rig of before issue #17 (no noise, ideal converter, no levelling)")
    parser.add_argument("--case", action="append", default=None, metavar="NAME", help="run only this case")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(None if argv is None else list(argv))
    rep = run_all(Path(args.scenarios), Path(args.out), quick=args.quick, progress=not args.quiet, cases=args.case,
                  idealised=args.idealised)
    print(f"report: {rep.out / 'report.md'}, {rep.out / 'report.html'}, {rep.out / 'paper_comparison.json'} "
          f"({len(rep.figures)} figures, {rep.wall_s:.0f} s)")
    width = max(len(m) for m, _, _ in METRICS)
    for row in rep.rows:
        if row["paper"] is not None or row["simulation"] is not None:
            print(f"  {row['metric']:<{width}} {row['case']:<12} paper {_paper(row['paper']):>8}  "
                  f"simulation {_fmt(row['simulation']):>8}")
    if rep.status == "interrupted":
        return EXIT_INTERRUPTED
    # An unstable case (the literal gains; a drift out of the stroke) is a finding the report shows,
    # not a failure of the report; an FMU that failed is.
    failed = [c for cases in rep.runs.values() for c in cases.values() if c.result.status == "failed"]
    return EXIT_SIMULATION_FAILED if failed else EXIT_OK


__all__ = ["CASES", "METRICS", "PAPER", "Report", "comparison_rows", "main", "run_all"]
