"""Result files in MAT, MF4 and Parquet, read back with each ecosystem's own reader (scipy.io,
asammdf, pyarrow) and compared with the case CSV sample by sample: all hold float64 and the CSV is
written with 17 significant digits, so equality is exact, not within a tolerance."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from pvi_cosim.io.atomic import read_csv

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pvi_cosim", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=600)


@pytest.fixture(scope="module")
def hammer_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("formats")
    # The blow moved to 0.1 s: 0.3 s of record hold it and 0.2 s of the response (non-trivial samples).
    p = cli("run", str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(out), "--quiet", "--no-plots",
            "--case", "tdc", "--case", "passive", "--set", "experiment.stop=0.3",
            "--set", "disturbances.blow.times=[0.1]",
            "--format", "csv,mat,mf4,parquet")
    assert p.returncode == 0, p.stderr
    return out


def _strings(chars: np.ndarray) -> list[str]:
    return ["".join(chars[:, j]).rstrip() for j in range(chars.shape[1])]


@pytest.mark.parametrize("case", ["tdc", "passive"])
def test_mat_result_layout(hammer_run: Path, case: str) -> None:
    csv = read_csv(hammer_run / f"{case}.csv")
    assert np.max(np.abs(csv["plant.a_p"])) > 1e-3  # the blow is in the record
    d = scipy.io.loadmat(str(hammer_run / f"{case}.mat"), chars_as_strings=False)
    aclass = ["".join(row).rstrip() for row in d["Aclass"]]
    assert aclass == ["Atrajectory", "1.1", "", "binTrans"]
    names, descs = _strings(d["name"]), _strings(d["description"])
    info = d["dataInfo"]
    assert names[0] == "time" and list(info[:, 0]) == [0, 1, 0, -1]
    assert names[1:len(csv)] == list(csv)[1:]
    for j, name in enumerate(names):
        if name in csv:
            matrix, col = d[f"data_{2 if info[0, j] in (0, 2) else 1}"], info[1, j]
            assert info[0, j] in (0, 2)
            np.testing.assert_array_equal(matrix[col - 1, :], csv[name])
    assert descs[names.index("plant.a_p")].endswith("[m/s2]")
    assert descs[names.index("force")].endswith("[N]")
    # the case's parameters sit in data_1 (start and end value)
    j = names.index("controller.enabled")
    assert info[0, j] == 1 and list(d["data_1"][info[1, j] - 1]) == ([1.0, 1.0] if case == "tdc" else [0.0, 0.0])


def test_mf4_one_group_per_case(hammer_run: Path) -> None:
    from asammdf import MDF

    mdf = MDF(str(hammer_run / "hammer.mf4"))
    try:
        groups = [g.channel_group.acq_name for g in mdf.groups]
        assert groups == ["tdc", "passive"]
        for gi, case in enumerate(groups):
            csv = read_csv(hammer_run / f"{case}.csv")
            for name in list(csv)[1:]:
                s = mdf.get(name, group=gi)
                np.testing.assert_array_equal(s.timestamps, csv["time"])
                np.testing.assert_array_equal(s.samples, csv[name])
            a = mdf.get("plant.a_p", group=gi)
            assert a.unit == "m/s2" and "component=plant" in a.comment and "causality=output" in a.comment
            assert mdf.get("force", group=gi).unit == "N"
    finally:
        mdf.close()


def test_parquet_table_with_units(hammer_run: Path) -> None:
    import pyarrow.parquet as pq

    csv = read_csv(hammer_run / "tdc.csv")
    table = pq.read_table(str(hammer_run / "tdc.parquet"))
    assert table.column_names == list(csv)
    for name in csv:
        np.testing.assert_array_equal(table.column(name).to_numpy(), csv[name])
    assert table.schema.field("plant.a_p").metadata[b"unit"] == b"m/s2"
    assert table.schema.metadata[b"case"] == b"tdc"


def test_record_formats_in_scenario_and_unknown_format(tmp_path: Path) -> None:
    p = cli("run", str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(tmp_path), "--quiet", "--no-plots",
            "--case", "passive", "--set", "experiment.stop=0.05", "--set", "record.formats=[parquet]")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "passive.parquet").is_file() and not (tmp_path / "passive.csv").exists()
    p = cli("run", str(ROOT / "scenarios" / "hammer.yaml"), "--format", "csv,hdf5")
    assert p.returncode == 2 and p.stderr.strip().splitlines() == [
        "pvi-cosim: error: --format: 'hdf5' is not a result format (csv, mat, mf4, parquet)"]


def test_mat_opens_in_a_reader_of_the_layout(hammer_run: Path) -> None:
    """DyMat, a third-party Python reader of Dymola/OpenModelica result files, reads ours."""
    dymat = pytest.importorskip("DyMat", reason="DyMat (a reader of the Dymola result layout) is not installed")
    csv = read_csv(hammer_run / "tdc.csv")
    d = dymat.DyMatFile(str(hammer_run / "tdc.mat"))
    np.testing.assert_array_equal(d.abscissa("plant.a_p", valuesOnly=True), csv["time"])
    for name in list(csv)[1:]:
        np.testing.assert_array_equal(d.data(name), csv[name])
    assert d.description("plant.a_p").endswith("[m/s2]")
    assert list(d.data("controller.Mbar_p")) == [0.04, 0.04]  # a parameter: its first and last value
