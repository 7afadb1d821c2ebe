"""The paper-reproduction layer: plain-Python loops against the FMUs, PID tuning, the TDC search
rules, and `pvi-cosim report` producing every figure and row (short runs)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.app import report
from pvi_cosim.app.cli import main
from pvi_cosim.app.runner import run_scenario
from pvi_cosim.design import pid_tuning, tdc_search
from pvi_cosim.design.loops import make_law, run_loop
from pvi_cosim.scenario.schema import Scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("case", ["tdc", "pid", "tdc_tuned"])
def test_plain_loop_equals_cosimulation(tmp_path, case):
    # The design searches use the loops; they are only valid if they are the co-simulation.
    sc = Scenario.load(ROOT / "scenarios" / "hammer.yaml", ["experiment.stop=1.5"])
    run = run_scenario(sc, tmp_path, cases=[case], progress=False, plots=False)
    cosim = run.cases[0].result.columns["plant.a_p"]
    ctl = sc.system(case).component("controller")
    params = {k: v for k, v in ctl.parameters.items() if k != "enabled"}
    law = make_law("pid" if "Pid" in ctl.fmu.name else "tdc", params)
    loop = run_loop(law, None, 1e-3, force=pid_tuning.hammer_force(1.5))
    assert np.max(np.abs(loop["a_p"] - cosim)) <= 1e-12 * np.max(np.abs(cosim))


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


def test_report_missing_scenario_is_bad_input(tmp_path, capsys):
    code = main(["report", "--quick", "--scenarios", str(tmp_path), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "hammer.yaml" in err[0] and "not found" in err[0]
