"""Sustained actuator saturation is an unstable run; `expect: unstable` cases demonstrate one."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.analysis.saturation import check, first_violation
from pvi_cosim.app.cli import main
from pvi_cosim.core.results import RunResult
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.scenario.schema import SaturationModel

ROOT = Path(__file__).resolve().parents[2]
HAMMER = ROOT / "scenarios" / "hammer.yaml"
SPEC = SaturationModel(limit=10.0, max_fraction=0.2, window=1.0)


def test_first_violation_is_the_end_of_the_first_window_over_the_share():
    t = np.arange(5001) * 1e-3
    x = np.zeros_like(t)
    x[2000:2150] = 10.0   # 150 ms at the limit: 15 % of any window, allowed
    assert first_violation(t, x, SPEC) is None
    x[3000:3250] = -10.0  # 250 ms at the other limit: the window ending at sample 3249 holds 25 %...
    end, share = first_violation(t, x, SPEC)
    # ... but the first window over 20 % is the one that takes in the 201st saturated sample.
    assert end == pytest.approx(3.200) and share == pytest.approx(0.201)
    x[:] = 9.99  # near the limit is not at it
    assert first_violation(t, x, SPEC) is None


def test_check_reclassifies_only_an_ok_run():
    t = np.arange(2001) * 1e-3
    cols = {"controller.V_valve": np.where(np.arange(2001) % 2 == 0, 10.0, -10.0)}
    r = check(RunResult(time=t, columns=dict(cols)), {"controller.V_valve": SPEC})
    assert r.status == "unstable" and r.failed_at == pytest.approx(0.999)  # the first full window
    assert "controller.V_valve" in r.message and "limit cycle" in r.message
    failed = RunResult(time=t, columns=dict(cols), status="failed", message="FMU error")
    assert check(failed, {"controller.V_valve": SPEC}).message == "FMU error"


def _run(tmp_path, *extra: str) -> tuple[int, dict]:
    code = main(["run", str(HAMMER), "--out", str(tmp_path), "--quiet", "--no-plots", *extra])
    return code, json.loads((tmp_path / "metrics.json").read_text())


def test_literal_gains_are_an_expected_instability(tmp_path, capsys):
    code, doc = _run(tmp_path, "--case", "tdc_literal", "--set", "experiment.stop=2.0")
    assert code == 0, capsys.readouterr().err
    m = doc["cases"]["tdc_literal"]
    assert m["status"] == "unstable" and m["expect"] == "unstable" and m["partial"] is False
    assert "controller.V_valve" in m["message"]
    assert len(read_csv(tmp_path / "tdc_literal.csv")["time"]) == 2001  # every row kept
    assert "unstable (expected)" in capsys.readouterr().out


def test_beyond_the_upper_stability_end_is_unstable(tmp_path, capsys):
    # M̄' = 2.0 > 1.29: a ~235 Hz valve chatter with a small payload acceleration (docs/stability.md).
    code, doc = _run(tmp_path, "--case", "tdc", "--set", "experiment.stop=2.0",
                     "--set", "components.controller.parameters.Mbar_p=2.0")
    assert code == 1
    assert doc["cases"]["tdc"]["status"] == "unstable"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "case tdc" in err[0] and "saturation.controller.V_valve" in err[0]


def test_an_expected_instability_that_is_gone_fails(tmp_path, capsys):
    code, _ = _run(tmp_path, "--case", "tdc", "--set", "experiment.stop=1.5", "--set", "cases.tdc.expect=unstable")
    assert code == 1
    err = capsys.readouterr().err
    assert "cases.tdc.expect" in err and "ran to the end" in err


@pytest.mark.parametrize("override, key", [
    ("saturation={controller.V_valve: {limit: 10.0, max_fraction: 0.2, window: 0.0001}}", "window"),
    ("saturation={controller.V_valve: {limit: 10.0, max_fraction: 1.5, window: 1.0}}", "max_fraction"),
    ("cases.tdc.expect=maybe", "expect"),
])
def test_bad_saturation_or_expect_is_bad_input(tmp_path, capsys, override, key):
    code = main(["run", str(HAMMER), "--out", str(tmp_path), "--quiet", "--set", override])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0] and "hammer.yaml" in err[0]
