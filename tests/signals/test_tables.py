"""Tables of signals (pvi_cosim.tables): reading CSV and MAT, sampling with the FMI conventions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy.simulation import Input
from scipy.io import savemat

from pvi_cosim.core.errors import BadInput
from pvi_cosim.signals.tables import check_fits, load_table


def _write(tmp_path: Path, text: str, name: str = "t.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_csv_columns_keep_their_type_and_unit(tmp_path: Path) -> None:
    p = _write(tmp_path, "# a comment\ntime,x [mm],n,on\n0,0.5,1,true\n\n1,1.5,-2,false\n")
    t = load_table(p)
    assert t.time.tolist() == [0.0, 1.0]
    assert t.columns["x"].dtype == np.float64 and t.columns["n"].dtype == np.int64
    assert t.columns["on"].dtype == bool and t.columns["on"].tolist() == [True, False]
    assert t.units == {"x": "mm", "n": None, "on": None}
    assert list(load_table(p, ["n"]).columns) == ["n"]


def test_linear_hold_ends_and_discontinuity(tmp_path: Path) -> None:
    t = load_table(_write(tmp_path, "time,y,k\n0,0,1\n1,1,2\n1,5,3\n2,6,4\n"))
    grid = np.array([-1.0, 0.0, 0.5, 0.999, 1.0, 1.5, 2.0, 3.0])
    assert t.sample("y", grid).tolist() == pytest.approx([0, 0, 0.5, 0.999, 5, 5.5, 6, 6], abs=1e-15)
    assert t.sample("y", grid, hold=True).tolist() == [0, 0, 0, 0, 5, 5, 6, 6]
    # Held (Integer, Boolean targets): left value before the repeated stamp, right value from it.
    assert t.sample("k", grid, hold=True).tolist() == [1, 1, 1, 1, 3, 3, 4, 4]
    assert t.sample("k", grid, hold=True).dtype == np.int64
    # An event within isclose of a grid time is reached at that grid time (as fmpy does).
    assert t.sample("y", np.array([1.0 - 1e-12]))[0] == 5.0


def test_sampling_matches_fmpy_bit_for_bit(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    times = np.sort(rng.uniform(0, 1, 40)).round(3)
    times = np.concatenate([[0.0], times, [times[10]], [1.0]])
    times.sort()
    values = rng.normal(size=len(times))
    body = "".join(f"{a!r},{b!r}\n" for a, b in zip(times.tolist(), values.tolist(), strict=True))
    t = load_table(_write(tmp_path, "time,y\n" + body))
    grid = np.arange(101) * 0.01
    ours = t.sample("y", grid)
    table = values[np.newaxis, :]
    theirs = [Input.interpolate(g, times, table, discrete=False, after_event=True)[0][0] for g in grid]
    assert ours.tolist() == theirs  # the same weights, so the same bits


def test_mat_vectors_and_matrix(tmp_path: Path) -> None:
    p = tmp_path / "v.mat"
    savemat(p, {"time": np.array([0.0, 1.0]), "u": np.array([1.0, 2.0]), "n": np.array([3, 4], dtype=np.int32)})
    t = load_table(p)
    assert t.columns["u"].tolist() == [1.0, 2.0] and t.columns["n"].dtype == np.int64
    q = tmp_path / "m.mat"
    savemat(q, {"data": np.array([[0.0, 5.0], [2.0, 7.0]]), "names": np.array(["time", "force"], dtype=object)})
    assert load_table(q).sample("force", np.array([1.0])).tolist() == [6.0]


@pytest.mark.parametrize(("text", "message"), [
    ("time,y\n0,1\n2,1\n1,1\n", "t.csv: row 4, column 'time': time goes back (2 -> 1)"),
    ("time,y\n0,1\n1,nan\n", "t.csv: row 3, column 'y': must be a finite number, got nan"),
    ("time,y\n0,1\n1,1e300\n", "t.csv: row 3, column 'y': 1e+300 is beyond +-1e+15"),  # the one number rule
    ("time,y\n0,1\n1,abc\n", "t.csv: row 3, column 'y': not a number"),  # the cell is not quoted
    ("time,y\n0,1\n1,1\n1,2\n1,3\n", "t.csv: row 5, column 'time': time 1 appears three times"),
    ("time,y\n0,1,2\n", "t.csv: row 2: 3 values, the header has 2"),
    ("", "t.csv: empty table"),
    ("time,y,y\n0,1,2\n", "t.csv: row 1: column name 'y' is empty or repeated"),
])
def test_bad_tables_are_refused_with_file_row_and_column(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(BadInput) as err:
        load_table(_write(tmp_path, text))
    assert str(err.value).startswith(f"{tmp_path}/{message}")


def test_missing_column_unknown_format_and_type_fit(tmp_path: Path) -> None:
    p = _write(tmp_path, "time,y,n\n0,0.5,300\n1,1.0,2\n")
    with pytest.raises(BadInput, match=r"t.csv: column 'z' not found \(columns: y, n\)"):
        load_table(p, ["z"])
    with pytest.raises(BadInput, match=r"unknown table format '.txt'"):
        load_table(tmp_path / "x.txt")
    t = load_table(p)
    check_fits(t, "n", "Int16", "b.n")
    with pytest.raises(BadInput, match=r"t.csv: row 2, column 'n': 300 does not fit b.n \(Int8, integers -128..127\)"):
        check_fits(t, "n", "Int8", "b.n")
    with pytest.raises(BadInput, match=r"row 2, column 'y': 0.5 does not fit b.k \(Integer"):
        check_fits(t, "y", "Integer", "b.k")
    with pytest.raises(BadInput, match=r"row 2, column 'n': 300 is not a Boolean"):
        check_fits(t, "n", "Boolean", "b.on")
