"""The paper-reproduction layer: plain-Python loops against the FMUs, PID tuning, the TDC search
rules, and `pvi-cosim report` producing every figure and row (short runs)."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from pvi_cosim.app import report
from pvi_cosim.app.cli import main
from pvi_cosim.app.runner import run_scenario
from pvi_cosim.design import pid_tuning, tdc_search
from pvi_cosim.design.loops import make_law, run_loop
from pvi_cosim.scenario.schema import Scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(("scenario", "case"), [("hammer", "tdc"), ("hammer", "pid"), ("hammer", "tdc_tuned"),
                                              ("seismic", "tdc"), ("seismic", "pid")])
def test_plain_loop_equals_cosimulation(tmp_path, scenario, case):
    # The design searches use the loops; they are only valid if they are the co-simulation: the
    # realistic rig (noise, gain, converter) and the levelling loop included.
    stop = 1.5
    sc = Scenario.load(ROOT / "scenarios" / f"{scenario}.yaml", [f"experiment.stop={stop}"])
    run = run_scenario(sc, tmp_path, cases=[case], progress=False, plots=False)
    cols = run.cases[0].result.columns
    system = sc.system(case)
    ctl = system.component("controller")
    params = {k: v for k, v in ctl.parameters.items() if k != "enabled"}
    law = make_law("pid" if "Pid" in ctl.fmu.name else "tdc", params)
    lev = make_law("levelling", system.component("levelling").parameters)
    plant = system.component("plant").parameters
    if scenario == "hammer":
        loop = run_loop(law, plant, 1e-3, force=pid_tuning.hammer_force(stop), levelling=lev)
    else:
        n = round(stop / 1e-3) + 1
        loop = run_loop(law, plant, 1e-3, x_base=cols["base_displacement"][:n], v_base=cols["base_velocity"][:n],
                        a_base=cols["base_acceleration"][:n], levelling=lev)
    cosim = cols["plant.a_p"]
    assert np.max(np.abs(loop["a_p"] - cosim)) <= 1e-12 * np.max(np.abs(cosim))
    assert np.array_equal(loop["V_level"], cols["levelling.V_level"])
    if "controller.Hhat" in cols:
        assert np.array_equal(loop["Hhat"], cols["controller.Hhat"])


def test_pid_tuning_improves_a_feasible_start_and_keeps_its_margin():
    start = pid_tuning.START
    before = pid_tuning.settling(pid_tuning.hammer_response(start))
    res = pid_tuning.tune(max_evaluations=25)
    assert res.evaluations <= 30
    assert math.isfinite(res.settling_time_s) and res.settling_time_s < before
    assert math.isfinite(res.settling_time_2x_s)  # 6 dB gain margin held
    assert res.gains["kd"] <= pid_tuning.KD_MAX * 1.001
    assert res.passive_settling_time_s == pytest.approx(3.1618, abs=2e-3)


def test_pid_tuning_rejects_an_unstable_candidate():
    # The model-based PidParams defaults (a triple pole at 10 Hz ignoring the valve lag) do not settle.
    defaults = make_law("pid").p
    gains = {g: getattr(defaults, g) for g in pid_tuning.GAINS}
    assert math.isnan(pid_tuning.settling(pid_tuning.hammer_response(gains)))


def _candidate(**kw: float) -> tdc_search.Candidate:
    base = dict(Mbar_p=0.3, f_n=22.0, zeta=1.0, transmissibility_peak=0.01, transmissibility_rms_1_10hz=0.01,
                transmissibility_rms_10_30hz=0.01, settling_time_2pct_s=0.1, mbar_low=0.03, mbar_high=1.2,
                score=0.5)
    base.update(kw)
    return tdc_search.Candidate(**base)


def test_tdc_search_qualification_rules():
    assert _candidate().qualifies
    assert not _candidate(score=1.01).qualifies  # misses a seismic target
    assert not _candidate(settling_time_2pct_s=1.2).qualifies  # slower than the paper's TDC
    assert not _candidate(mbar_high=0.5).qualifies  # 4.4 dB from the upper stability end
    lo, hi = _candidate().margin_db
    assert lo == pytest.approx(20.0) and hi == pytest.approx(20 * math.log10(4.0))
    # The 10-30 Hz target is the better of the paper's TDC and the passive isolator.
    assert tdc_search.TARGETS["transmissibility_rms_10_30hz"] == 0.0445


def test_report_writes_every_figure_and_row(tmp_path, capsys):
    out = tmp_path / "rep"
    code = main(["report", "--quick", "--quiet", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    rows = json.loads((out / "paper_comparison.json").read_text())
    assert all(set(r) == {"metric", "case", "paper", "simulation"} for r in rows)
    keyed = {(r["metric"], r["case"]): r for r in rows}
    for metric, _, _ in report.METRICS:
        for case in report.CASES:
            assert (metric, case) in keyed
    assert keyed[("transmissibility_peak", "passive")]["paper"] == 9.8406
    assert keyed[("settling_time_2pct_s", "tdc")]["paper"] == 0.99
    assert keyed[("tde_error_ratio_hammer", "tdc")]["paper"] == 0.050
    for metric in ("transmissibility_peak", "transmissibility_rms_1_10hz", "transmissibility_rms_10_30hz"):
        for case in report.CASES:
            assert keyed[(metric, case)]["simulation"] > 0
    for metric in ("tde_error_ratio_seismic", "tde_error_ratio_hammer", "tde_error_ratio_combined"):
        assert keyed[(metric, "tdc")]["simulation"] > 0
        assert keyed[(metric, "passive")]["simulation"] is None  # no TDE without TDC
    figs = sorted(p.name for p in out.glob("fig*.png"))
    assert [f[:5] for f in figs] == [f"fig{n:02d}" for n in range(7, 17)]
    assert all((out / f).stat().st_size > 10_000 for f in figs)
    md = (out / "report.md").read_text()
    page = (out / "report.html").read_text()
    assert "QUICK mode" in md and all(f in md for f in figs)
    assert page.count("data:image/png;base64,") == len(figs) and ".png'" not in page
    assert "tdc_literal" in md and "OUTSIDE the stable range" in md
    # The compact matrix comes first; tdc_literal shows how it ended instead of numbers; no doubled
    # phrases; each note once; the HTML is rendered Markdown (a table, no raw backticks or pipes).
    assert md.index("| figure | paper passive |") < md.index("## Notes") < md.index("## Run status")
    assert "unstable at t = " in md and "unstable run: unstable" not in md and "run unstable" not in md
    notes = [line for line in md.splitlines() if line.startswith("- [")]
    assert len(notes) == len({n.split("] ", 1)[1].rsplit(" (", 1)[0] for n in notes})
    assert "<table>" in page and "<code>passive</code>" in page and "`" not in page.split("<body>")[1]


def test_report_page_renders_in_headless_chromium(tmp_path: Path) -> None:
    # A reader opens report.html in a browser: render a small page of the report's own renderer
    # and take a screenshot; the page must show content (not a blank or an error page).
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install chromium)")
    blocks = [("h1", "report"), ("p", "cases `passive` and `tdc`"),
              ("table", (["figure", "paper", "`tdc`"], [["T peak", "0.1932", "0.27 (+40 %) [1]"]])),
              ("li", "[1] a note")]
    page = tmp_path / "report.html"
    page.write_text(report.render_html(blocks), encoding="utf-8")
    shot = tmp_path / "shot.png"
    subprocess.run([exe, "--headless", "--no-sandbox", "--disable-gpu", f"--screenshot={shot}",
                    "--window-size=800,600", page.as_uri()], check=True, capture_output=True, timeout=120)
    img = plt.imread(shot)
    dark = np.mean(img[..., :3], axis=2) < 0.5
    assert 0.002 < dark.mean() < 0.3  # text and table lines on a white page


def test_report_missing_scenario_is_bad_input(tmp_path, capsys):
    code = main(["report", "--quick", "--scenarios", str(tmp_path), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hammer.yaml" in err[0] and "not found" in err[0]
