"""Termination and arrays as the standard says (issue #22 item 5): an FMU that ends the simulation
itself finishes the run early (exit 0, rows kept, a note), and FMI 3.0 array outputs are recorded
one column per element or refused by name (the C test FMUs Terminate2, Terminate3, Array3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.app.cli import main
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import Component, System
from pvi_cosim.cosim.master import simulate
from pvi_cosim.io.atomic import read_csv


def one(fmu: Path, name: str = "u") -> System:
    return System([Component(name, fmu)], [])


@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "python"])
def test_fmi2_discard_with_terminated_finishes_early(c_fmus, kernel):
    # Steps from t = 0, 0.1, 0.2, 0.3 complete (count 1..4); the step from t = 0.4 >= t_end = 0.35
    # returns fmi2Discard with fmi2Terminated: the run ends there, the rows up to t = 0.4 kept.
    r = simulate(one(c_fmus["Terminate2"]), stop=1.0, step=0.1, record=["u.count"], kernel=kernel)
    assert (r.status, r.ok, r.steps) == ("finished_early", True, 4)
    assert r.message == ("u: fmi2DoStep(0.4, 0.1) returned discard with fmi2Terminated: the FMU ended the "
                         "simulation at t = 0.4 s")
    np.testing.assert_allclose(r.time, [0, 0.1, 0.2, 0.3, 0.4])
    assert r.columns["u.count"].tolist() == [0, 1, 2, 3, 4]
    assert r.failed_at == pytest.approx(0.4)


def test_fmi2_discard_without_terminated_still_fails(test_fmus):
    # The Accumulator's failed step is a plain fmi2Discard (pythonfmu): not a termination.
    from pvi_cosim.core.system import VarRef

    s = System([Component("plant", test_fmus["Accumulator"], {"fail_at": 0.2})], [],
               {"kick": [VarRef("plant", "kick")]})
    r = simulate(s, stop=0.5, step=0.1, signals={"kick": np.zeros(6)}, record=["plant.x"])
    assert r.status == "failed" and "returned discard" in r.message and "Terminated" not in r.message


def test_fmi3_terminate_simulation_finishes_early_with_the_completed_step(c_fmus):
    # The step from 0.3 reaches t_end = 0.35 at 0.4: it completes (count 4) and sets terminateSimulation.
    r = simulate(one(c_fmus["Terminate3"]), stop=1.0, step=0.1, record=["u.count"])
    assert (r.status, r.ok, r.steps) == ("finished_early", True, 4)
    assert r.message == ("u: fmi3DoStep(0.3, 0.1) set terminateSimulation: the FMU ended the simulation "
                         "at t = 0.4 s")
    np.testing.assert_allclose(r.time, [0, 0.1, 0.2, 0.3, 0.4])
    assert r.columns["u.count"].tolist() == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("name", ["Terminate2", "Terminate3"])
def test_simulate_command_exits_0_with_a_note(c_fmus, tmp_path, capsys, name):
    out = tmp_path / "out.csv"
    assert main(["simulate", str(c_fmus[name]), "--stop", "1", "--step", "0.1", "-o", str(out),
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "note:" in err and "finished early" in err and "ended the simulation" in err, err
    data = read_csv(out)
    assert data["time"].tolist() == pytest.approx([0, 0.1, 0.2, 0.3, 0.4])


def test_array_outputs_are_one_column_per_element(c_fmus):
    r = simulate(one(c_fmus["Array3"], "a"), stop=0.3, step=0.1, record=["a.y", "a.n"])
    assert r.ok, r.message
    assert [c for c in r.columns] == ["a.y[1]", "a.y[2]", "a.y[3]", "a.n[1]", "a.n[2]"]
    t = np.array([0, 0.1, 0.2, 0.3])
    for i in (1, 2, 3):
        np.testing.assert_allclose(r.columns[f"a.y[{i}]"], i * t, rtol=1e-12)
    assert r.columns["a.n[1]"].tolist() == [0, 1, 2, 3] and r.columns["a.n[2]"].tolist() == [0, -1, -2, -3]
    assert r.columns["a.n[1]"].dtype.kind == "i"


def test_an_array_sized_by_a_structural_parameter_is_refused_by_name(c_fmus, capsys):
    with pytest.raises(BadInput, match="a.z is an array whose size the structural parameter nz sets"):
        simulate(one(c_fmus["Array3"], "a"), stop=0.3, step=0.1, record=["a.z"])
    # `pvi-cosim simulate` records every output by default: the array it cannot record is named.
    assert main(["simulate", str(c_fmus["Array3"]), "--quiet"]) == 2
    assert "z is an array whose size the structural parameter nz sets" in capsys.readouterr().err


def test_simulate_command_writes_array_columns(c_fmus, tmp_path):
    out = tmp_path / "a.csv"
    assert main(["simulate", str(c_fmus["Array3"]), "--record", "y", "n", "--stop", "0.2", "--step", "0.1",
                 "-o", str(out), "--quiet"]) == 0
    data = read_csv(out)
    assert list(data) == ["time", "y[1]", "y[2]", "y[3]", "n[1]", "n[2]"]
    assert data["y[3]"].tolist() == pytest.approx([0, 0.3, 0.6])


def test_scenario_run_finishes_early_exit_0_with_the_rows_and_a_note(c_fmus, tmp_path, capsys):
    import json

    import yaml

    doc = {"name": "ends", "components": {"t": {"fmu": str(c_fmus["Terminate2"])}},
           "experiment": {"stop": 1.0, "step": 0.1}, "record": {"variables": ["t.count"]}}
    path = tmp_path / "ends.yaml"
    path.write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 0
    case = json.loads((out / "metrics.json").read_text())["cases"]["default"]
    assert case["partial"] is True and case["rows"] == 5 and "ended the simulation at t = 0.4 s" in case["message"]
    assert read_csv(out / "default.csv")["t.count"].tolist() == [0, 1, 2, 3, 4]
    assert "finished" in capsys.readouterr().out
