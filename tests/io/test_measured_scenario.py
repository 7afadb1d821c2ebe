"""scenarios/seismic_measured.yaml: the plant driven by a recorded (synthetic) floor acceleration in
an MF4 file, and the one-line refusals of bad records before anything runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.io.atomic import read_csv
from pvi_cosim.io.synthetic_record import ground_acceleration
from pvi_cosim.io.synthetic_record import main as synthetic_record
from pvi_cosim.signals.measurements import load_mf4

ROOT = Path(__file__).resolve().parents[2]
MEASURED = ROOT / "scenarios" / "seismic_measured.yaml"
RECORD = ROOT / "scenarios" / "records" / "ground_measured.mf4"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pvi_cosim", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=600)


def test_the_shipped_record_is_what_the_command_makes(tmp_path: Path) -> None:
    assert synthetic_record([str(ROOT / "scenarios" / "seismic.yaml"), "-o", str(tmp_path / "g.mf4")]) == 0
    ours, shipped = load_mf4(tmp_path / "g.mf4"), load_mf4(RECORD)
    assert list(shipped.columns) == ["ground.acc", "rig.temperature"] and shipped.units["ground.acc"] == "m/s2"
    for name in shipped.columns:
        np.testing.assert_array_equal(ours.columns[name], shipped.columns[name])
    np.testing.assert_array_equal(ours.time, shipped.time)


def test_measured_ground_drives_the_plant(tmp_path: Path) -> None:
    p = cli("run", str(MEASURED), "--case", "passive", "--set", "experiment.stop=3", "--out", str(tmp_path),
            "--quiet", "--no-plots")
    assert p.returncode == 0, p.stderr
    run = read_csv(tmp_path / "passive.csv")
    _, source, _ = ground_acceleration(ROOT / "scenarios" / "seismic.yaml")
    ref = source[: len(run["time"])]
    peak = float(np.max(np.abs(ref)))
    assert peak > 0.01  # the floor is moving (m/s2)
    # What the record loses: the 500 Hz decimation's FIR cuts the source's content above ~200 Hz and the
    # spline back onto 1 kHz does not restore it: measured 1.7e-3 of the peak; float32 adds 1e-7.
    assert np.max(np.abs(run["base_acceleration"] - ref)) < 3.5e-3 * peak
    assert np.max(np.abs(run["plant.a_p"])) > 0.1 * peak


@pytest.mark.parametrize("sets, expected", [
    (["disturbances.ground.accel_column=ground.jerk"],
     r"ground_measured\.mf4: ground\.jerk: no such channel \(the file has ground\.acc, rig\.temperature\)"),
    (["disturbances.ground.scale=9.80665"],
     r"ground_measured\.mf4: ground\.acc: recorded in 'm/s2'; scale must be 1 to give m/s2, not 9\.80665"),
    (["disturbances.ground.accel_column=rig.temperature"],
     r"ground_measured\.mf4: rig\.temperature: recorded in 'K', not an acceleration unit"),
])
def test_bad_record_refused_before_the_run(tmp_path: Path, sets: list[str], expected: str) -> None:
    out = tmp_path / "out"
    p = cli("run", str(MEASURED), "--out", str(out), "--quiet", *[a for s in sets for a in ("--set", s)])
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "seismic_measured.yaml: disturbances.ground.path: " in lines[0], lines
    assert re.search(expected, lines[0]), lines[0]
    assert not out.exists()  # refused before any FMU ran or any result was written


def test_truncated_record_refused(tmp_path: Path) -> None:
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(RECORD.read_bytes()[: RECORD.stat().st_size // 2])
    p = cli("run", str(MEASURED), "--out", str(tmp_path / "out"), "--set", f"disturbances.ground.path={cut}")
    assert p.returncode == 2
    [line] = p.stderr.strip().splitlines()
    assert f"disturbances.ground.path: {cut}: not a readable MDF file" in line
