"""The report's notes quote computed numbers only, and say what the project's own analysis says."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pvi_cosim.analysis import stability
from pvi_cosim.app import report
from pvi_cosim.app import report_notes as notes
from pvi_cosim.scenario.schema import Scenario

ROOT = Path(__file__).resolve().parents[2]

#: Numerals that are names, not quantities: equation, reference and figure numbers, the metrics' bands
#: and the 2 % settling definition (the metric is defined so: settling_time_2pct_s).
NAMES = re.compile(r"eq\. \(\d+\)|ref\. \[\d+\]|Fig\. \d+|\b1-10 Hz|\b10-30 Hz|\b2 % |\bfor 1-10 Hz")
NUMBER = re.compile(r"[-−+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


@pytest.fixture(scope="module")
def facts() -> notes.Facts:
    rep = report.Report(ROOT / "unused", quick=False)
    rep.scenarios = {n: Scenario.load(ROOT / "scenarios" / f"{n}.yaml") for n in report.SCENARIOS}
    f = report.report_facts(rep)  # no runs: the run-derived peak frequencies are given below
    return notes.Facts(**{**f.__dict__, "peak_hz": {"tdc": 6.0, "pid": 0.4, "tdc_tuned": 0.6}})


def _numbers(text: str) -> list[str]:
    return NUMBER.findall(NAMES.sub("", text))


def test_every_number_in_a_note_comes_from_the_facts(facts):
    """Render every note from the facts and from the facts scaled by 1.37: a number that does not move is
    written into the note (a literal), not computed."""
    plain, scaled = notes.all_notes(facts), notes.all_notes(facts.scaled(1.37))
    assert plain.keys() == scaled.keys() and len(plain) >= 12
    for key, text in plain.items():
        a, b = _numbers(text), _numbers(scaled[key])
        assert len(a) == len(b), (key, text, scaled[key])
        fixed = [x for x, y in zip(a, b, strict=True) if x == y]
        assert not fixed, f"{key}: {fixed} in {text!r} do not come from a computation"


def test_the_check_catches_a_literal(facts, monkeypatch):
    """The check above is not blind: a note with a number of its own fails it."""
    monkeypatch.setitem(notes.WHY, ("settling_time_2pct_s", "tdc"), lambda f: f"ringing at {f.pair_hz:.3g} Hz, 6 Hz")
    plain, scaled = notes.all_notes(facts), notes.all_notes(facts.scaled(1.37))
    key = "settling_time_2pct_s/tdc"
    assert [x for x, y in zip(_numbers(plain[key]), _numbers(scaled[key]), strict=True) if x == y] == ["6"]


def test_facts_are_the_scenarios_and_the_sampled_loop(facts):
    sc = Scenario.load(ROOT / "scenarios" / "hammer.yaml")
    tdc = sc.system("tdc").component("controller").parameters
    modes = stability.loop_modes(tdc["Mbar_p"], None, {k: tdc[k] for k in ("zeta", "f_n", "a_leak")})
    assert (facts.real_pole, facts.pair_hz, facts.pair_zeta) == (modes["real_pole"], modes["pair_hz"],
                                                                 modes["pair_zeta"])
    # The issue's reading of the project's own analysis (M̄' = 0.04): a real pole at -11.5 1/s and a pair
    # at 7.24 Hz, ζ = 0.40 -- not the critically damped 22 rad/s the old note claimed.
    assert (round(modes["real_pole"], 1), round(modes["pair_hz"], 2), round(modes["pair_zeta"], 2)) == (-11.5, 7.24,
                                                                                                       0.4)
    assert facts.literal_f_n == sc.system("tdc_literal").component("controller").parameters["f_n"]
    assert facts.blow_samples == round(facts.blow_ms / 1e3 / sc.model.experiment.step)
    assert facts.seed_peaks[0] < facts.seed_peaks[1]


def test_notes_say_what_the_analysis_says(facts):
    peak = notes.WHY["transmissibility_peak", "tdc"](facts)
    assert f"{facts.pair_hz:.3g} Hz" in peak and "22 rad/s = 3.5 Hz" in peak and "corner (22 rad/s" not in peak
    settling = notes.WHY["settling_time_2pct_s", "tdc"](facts)
    assert "almost exactly" not in settling and "limit cycles" in settling and "rings" not in settling
    assert "levelling" in notes.beyond_paper("pid", "transmissibility_peak", facts)
    assert "levelling" not in notes.beyond_paper("pid", "settling_time_2pct_s", facts)


@pytest.mark.parametrize("d, text", [(-0.3, "-0.3 %"), (-0.01, "±0 %"), (0.0, "±0 %"), (12.4, "+12 %"),
                                     (-12.6, "-13 %")])
def test_differences_never_print_minus_zero(d, text):
    assert report._pct(d) == text


def test_paper_values_are_printed_as_the_paper_gives_them():
    assert report._paper(9.8406) == "9.8406" and report._paper(0.0445) == "0.0445"
    assert report._signed(-0.0, 2) == "0.00" and report._signed(-1e-9, 2) == "0.00"
