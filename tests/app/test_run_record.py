"""run.json in every result folder, previous/ for an earlier run's files, and the lines a run prints."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from pvi_cosim.app.cli import main
from pvi_cosim.io import run_record

ROOT = Path(__file__).resolve().parents[2]
HAMMER = str(ROOT / "scenarios" / "hammer.yaml")


def _run(out: Path, *args: str) -> int:
    return main(["run", HAMMER, "--out", str(out), "--no-plots", "--set", "experiment.stop=0.2", *args])


def _record(folder: Path) -> dict:
    return json.loads((folder / "run.json").read_text())


def test_run_json_says_what_ran(tmp_path, capsys):
    out = tmp_path / "h"
    assert _run(out, "--case", "passive", "--case", "tdc", "--quiet") == 0
    doc = _record(out)
    assert doc["command"] == "run" and doc["status"] == "ok"
    assert doc["argv"][1:3] == ["run", HAMMER] and "experiment.stop=0.2" in doc["argv"]
    assert doc["scenario"]["overrides"] == ["experiment.stop=0.2"]
    assert doc["scenario"]["resolved"]["experiment"]["stop"] == 0.2  # the scenario as run, not as written
    assert doc["scenario"]["sha256"] == hashlib.sha256(Path(HAMMER).read_bytes()).hexdigest()
    import fmpy
    import numpy

    assert doc["versions"]["fmpy"] == fmpy.__version__ and doc["versions"]["numpy"] == numpy.__version__
    assert doc["versions"]["python"] and doc["versions"]["pvi-cosim"]
    assert set(doc["cases"]) == {"passive", "tdc"}
    for case in ("passive", "tdc"):
        c = doc["cases"][case]
        assert c["status"] == "ok" and c["rows"] == 201 and c["files"] == [f"{case}.csv"]
        assert c["started"] <= c["ended"]
    assert doc["started"] <= doc["ended"]
    plant = doc["case_fmus"]["tdc"]["plant"]
    assert doc["fmus"][plant]["sha256"] == hashlib.sha256(Path(plant).read_bytes()).hexdigest()
    assert sorted(doc["files"]) == ["metrics.json", "passive.csv", "tdc.csv"]
    assert doc["previous"] is None


def test_a_rerun_of_some_cases_moves_the_earlier_run_into_previous(tmp_path, capsys):
    out = tmp_path / "h"
    assert _run(out, "--case", "passive", "--case", "tdc", "--quiet") == 0
    (out / "notes.txt").write_text("mine")  # not a result: stays where it is
    first = (out / "passive.csv").read_bytes()
    assert _run(out, "--case", "tdc", "--quiet", "--set", "experiment.stop=0.1") == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "notes.txt", "previous", "run.json", "tdc.csv"]
    assert sorted(p.name for p in (out / "previous").iterdir()) == ["metrics.json", "passive.csv", "run.json",
                                                                   "tdc.csv"]
    assert (out / "previous" / "passive.csv").read_bytes() == first
    assert set(json.loads((out / "metrics.json").read_text())["cases"]) == {"tdc"}
    doc = _record(out)
    assert doc["previous"] == "previous/" and set(doc["cases"]) == {"tdc"}
    assert doc["scenario"]["overrides"] == ["experiment.stop=0.2", "experiment.stop=0.1"]
    assert _record(out / "previous")["scenario"]["overrides"] == ["experiment.stop=0.2"]
    # A third run replaces previous/ with the second run's files: one earlier run is kept, never a mix.
    assert _run(out, "--case", "passive", "--quiet") == 0
    assert sorted(p.name for p in (out / "previous").iterdir()) == ["metrics.json", "run.json", "tdc.csv"]


def test_results_of_a_run_without_a_record_move_too(tmp_path, capsys):
    """A folder written before run.json existed: the files this scenario writes are recognised by name."""
    out = tmp_path / "h"
    out.mkdir()
    for name in ("passive.csv", "pid.csv", "metrics.json", "response.png"):
        (out / name).write_text("old")
    (out / "other.csv").write_text("not this scenario's")
    assert _run(out, "--case", "tdc", "--quiet") == 0
    assert sorted(p.name for p in (out / "previous").iterdir()) == ["metrics.json", "passive.csv", "pid.csv",
                                                                   "response.png"]
    assert (out / "other.csv").read_text() == "not this scenario's"


def test_bad_input_moves_nothing(tmp_path, capsys):
    out = tmp_path / "h"
    assert _run(out, "--case", "passive", "--quiet") == 0
    assert _run(out, "--case", "nosuch", "--quiet") == 2
    assert not (out / "previous").exists() and (out / "passive.csv").is_file()


def test_a_line_per_case_and_quiet(tmp_path, capsys):
    assert _run(tmp_path / "a", "--case", "passive", "--case", "tdc") == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].startswith("scenario hammer: 2 cases (passive, tdc), 0.2 s simulated each")
    assert any(line.startswith("passive: ok") and "passive.csv" in line for line in text.splitlines())
    assert any(line.startswith("tdc: ok, TDE err ") for line in text.splitlines())
    assert _run(tmp_path / "b", "--case", "passive", "--quiet") == 0
    quiet = capsys.readouterr()
    assert not any(line.startswith(("scenario hammer: 1 case", "passive: ")) for line in quiet.out.splitlines())
    assert quiet.err == ""


def test_the_bar_names_the_case(capsys):
    from pvi_cosim.app.feedback import case_bar

    bar = case_bar("tdc", 2, 5)
    bar(1, 10)
    import time

    time.sleep(1.1)  # the bar shows after its one-second delay
    bar(5, 10)
    bar(-1, 10)
    assert "tdc (2/5)" in capsys.readouterr().err


def test_simulate_writes_a_record_beside_its_file(tmp_path, capsys):
    from pvi_cosim.toolchain.build import build_all

    out = tmp_path / "plant_out.csv"
    assert main(["simulate", str(build_all()["PviPlant"]), "--stop", "0.01", "-o", str(out), "--quiet"]) == 0
    doc = json.loads((tmp_path / "plant_out.run.json").read_text())
    assert doc["command"] == "simulate" and doc["status"] == "ok" and doc["files"] == ["plant_out.csv"]
    (fmu,) = doc["fmus"]
    assert doc["fmus"][fmu]["sha256"] == hashlib.sha256(Path(fmu).read_bytes()).hexdigest()
    assert doc["settings"]["stop"] == 0.01
    # An input the master refuses before it runs (1.5 for an Integer) leaves neither result nor record.
    bad = tmp_path / "bad_out.csv"
    assert main(["simulate", str(build_all()["PviPlant"]), "--stop", "0.01", "-o", str(bad), "--quiet",
                 "--set", "adc_bits=1.5"]) == 2
    assert not bad.exists() and not (tmp_path / "bad_out.run.json").exists()


def test_previous_files_never_leave_the_folder(tmp_path):
    """A record that names files outside its folder (edited, or from elsewhere) is not followed."""
    out = tmp_path / "r"
    out.mkdir()
    (tmp_path / "outside.csv").write_text("x")
    (out / "run.json").write_text(json.dumps({"files": ["../outside.csv", str(tmp_path / "outside.csv"),
                                                        "a.csv"]}))
    (out / "a.csv").write_text("a")
    assert sorted(p.name for p in run_record.previous_files(out, [])) == ["a.csv", "run.json"]
    assert run_record.retire_previous(out, []) == out / "previous"
    assert (tmp_path / "outside.csv").is_file() and (out / "previous" / "a.csv").is_file()


@pytest.mark.parametrize("value, expected", [(float("inf"), "inf"), (Path("a/b"), "a/b"), ((1, 2), [1, 2])])
def test_json_safe(value, expected):
    assert run_record.json_safe({"k": value}) == {"k": expected}


def test_sweep_folder_has_a_record(tmp_path):
    import yaml

    from pvi_cosim.app.sweep import dask_client, run_sweep
    from pvi_cosim.app.sweepfile import Sweep

    doc = {"name": "t", "scenario": HAMMER, "case": "tdc",
           "set": {"experiment.stop": 0.3, "disturbances.blow.times": [0.05]},
           "grid": {"plant.m_p": [87.0, -1.0]}}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    out = tmp_path / "out"
    with dask_client(workers=1) as client:
        run_sweep(Sweep.load(tmp_path / "s.yaml"), out, client=client, progress=False, plots=False)
    rec = _record(out)
    assert rec["command"] == "sweep" and rec["status"] == "ok"  # failed is a final status of a point
    assert {c["status"] for c in rec["cases"].values()} == {"ok", "failed"}
    assert rec["counts"] == {"ok": 1, "failed": 1}
    assert rec["scenario"]["case"] == "tdc" and rec["sweep"]["resolved"]["grid"]
    assert "sweep.csv" in rec["files"] and rec["fmus"]
