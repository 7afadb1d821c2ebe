"""The `table` kind and `simulate --input-file` read MAT (result layout), MF4 and Parquet like CSV:
the same table gives the same result to the bit; only the routed channels are read; units checked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.app.cli import main
from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.io.result_formats import Column, write_mat, write_mf4, write_parquet
from pvi_cosim.signals import tables
from pvi_cosim.signals.table_kind import TableSource, table_signals

# A ramp, a discontinuity at 0.5 (repeated time stamp), held integer and Boolean steps.
TABLE = """time,real_in,int_in,bool_in,enum_in
0,0,1,0,1
0.5,1,2,1,2
0.5,3,-3,0,3
1,4,4,1,1
"""


def _write(path: Path, time: np.ndarray, cols: dict[str, np.ndarray], units: dict[str, str | None]) -> Path:
    info = [Column(n, units.get(n), "", "rig", n, "output") for n in cols]
    fmt = path.suffix[1:]
    if fmt == "mat":
        write_mat(path, time, cols, info)
    elif fmt == "parquet":
        write_parquet(path, time, cols, info, "rig")
    else:
        write_mf4(path, [("rig", time, cols, info)])
    return path


@pytest.mark.parametrize("fmt", ["mat", "mf4", "parquet"])
def test_simulate_reads_each_format_as_the_csv(c_fmus, tmp_path: Path, fmt: str) -> None:
    csv_in = tmp_path / "in.csv"
    csv_in.write_text(TABLE)
    t = tables.load_table(csv_in)
    other = _write(tmp_path / f"in.{fmt}", t.time, {n: c.astype(float) for n, c in t.columns.items()}, {})
    outs = {}
    for name, inp in (("csv", csv_in), (fmt, other)):
        outs[name] = tmp_path / f"out_{name}.csv"
        assert main(["simulate", str(c_fmus["Feedthrough2"]), "--input-file", str(inp), "-o", str(outs[name]),
                     "--quiet", "--set", "p_string=hello"]) == 0
    text = outs["csv"].read_text()
    assert ",-3," in text  # the right value of the discontinuity reached the FMU
    assert outs[fmt].read_text() == text


def test_only_the_routed_channels_are_read(c_fmus, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    t = np.linspace(0.0, 1.0, 11)
    path = _write(tmp_path / "rig.mf4", t, {"a": t * 2, "b": t * 3, "c": t * 5}, {"b": "m"})
    asked: list[object] = []
    reader = tables.READERS[".mf4"]
    monkeypatch.setitem(tables.READERS, ".mf4", lambda p, columns=None: (asked.append(columns), reader(p, columns))[1])
    var = fmu_info(c_fmus["Feedthrough2"]).variable("len_in")  # a Real input in m
    source = TableSource(str(path))
    out = table_signals({"rig": source}, {"rig.b": [("f2.len_in", var)]}, np.array([0.0, 0.25, 1.0]), "s.yaml")
    assert asked == [["b"]]
    np.testing.assert_allclose(out["rig.b"], [0.0, 0.75, 3.0], rtol=1e-15)


def test_a_column_in_another_unit_is_refused(c_fmus, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t = np.linspace(0.0, 1.0, 11)
    path = _write(tmp_path / "rig.parquet", t, {"len_in": t * 1000.0}, {"len_in": "mm"})
    assert main(["simulate", str(c_fmus["Feedthrough2"]), "--input-file", str(path), "-o",
                 str(tmp_path / "out.csv"), "--quiet"]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert f"column 'len_in' of {path} is in mm, --input-file column len_in in m (1 mm = 0.001 m)" in line
    assert not (tmp_path / "out.csv").exists()


def test_simulate_writes_every_format(c_fmus, tmp_path: Path) -> None:
    csv_in = tmp_path / "in.csv"
    csv_in.write_text(TABLE)
    out = tmp_path / "res.csv"
    assert main(["simulate", str(c_fmus["Feedthrough2"]), "--input-file", str(csv_in), "-o", str(out), "--quiet",
                 "--format", "csv,mat,mf4,parquet", "--record", "real_out", "int_out"]) == 0
    csv = tables.load_table(out)
    for fmt in ("mat", "mf4", "parquet"):
        other = tables.load_table(out.with_suffix(f".{fmt}"))
        np.testing.assert_array_equal(other.time, csv.time)
        for name in ("real_out", "int_out"):
            np.testing.assert_array_equal(other.columns[name], csv.columns[name].astype(float), err_msg=fmt)
