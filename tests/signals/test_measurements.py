"""Measured records as tables: the MAT, MF4 and Parquet readers, and every bad file they refuse."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from pvi_cosim.core.errors import BadInput
from pvi_cosim.io.result_formats import Column, write_mat, write_mf4, write_parquet
from pvi_cosim.signals.measurements import check_unit, load_mat, load_mf4, load_parquet

T = np.linspace(0.0, 1.0, 1001)
COLS = {"ground.acc": np.sin(2 * np.pi * 3 * T), "ground.vel": np.cos(2 * np.pi * 3 * T) * 0.05}
INFO = [Column("ground.acc", "m/s2", "base acceleration", "ground", "acc", "output"),
        Column("ground.vel", "m/s", "base velocity", "ground", "vel", "output")]


def _written(tmp_path: Path, fmt: str) -> Path:
    path = tmp_path / f"rec.{fmt}"
    if fmt == "mat":
        write_mat(path, T, COLS, INFO)
    elif fmt == "parquet":
        write_parquet(path, T, COLS, INFO, "rig")
    else:
        write_mf4(path, [("rig", T, COLS, INFO)])
    return path


LOADERS = {"mat": load_mat, "mf4": load_mf4, "parquet": load_parquet}


@pytest.mark.parametrize("fmt", LOADERS)
def test_reads_back_what_we_write(tmp_path: Path, fmt: str) -> None:
    table = LOADERS[fmt](_written(tmp_path, fmt), ["ground.acc"])
    np.testing.assert_array_equal(table.time, T)
    assert list(table.columns) == ["ground.acc"] and table.units == {"ground.acc": "m/s2"}
    np.testing.assert_array_equal(table.columns["ground.acc"], COLS["ground.acc"])


def test_plain_mat_with_a_time_vector(tmp_path: Path) -> None:
    path = tmp_path / "plain.mat"
    scipy.io.savemat(str(path), {"time": T[:, None], "acc": COLS["ground.acc"], "label": "rig 3"})
    table = load_mat(path)
    assert list(table.columns) == ["acc"] and table.units == {"acc": None}
    np.testing.assert_array_equal(table.columns["acc"], COLS["ground.acc"])


def test_mf4_channels_of_two_rasters_joined_exactly(tmp_path: Path) -> None:
    from asammdf import MDF, Signal

    path = tmp_path / "two.mf4"
    fast, slow = np.arange(11) * 0.1, np.arange(6) * 0.2 + 0.05
    mdf = MDF(version="4.10")
    mdf.append([Signal(fast * 2.0, fast, name="a", unit="m/s2")])
    mdf.append([Signal(slow ** 2, slow, name="b", unit="N")])
    mdf.save(str(path))
    mdf.close()
    table = load_mf4(path, ["a", "b"])
    np.testing.assert_array_equal(table.time, np.union1d(fast, slow))
    # a is linear in t, so its interpolation on the extra stamps is exact up to rounding; after its
    # last sample (1.0 s) its end value holds, as the table rules say
    a, inside = table.columns["a"], table.time <= 1.0
    np.testing.assert_allclose(a[inside], table.time[inside] * 2.0, rtol=0, atol=1e-15)
    assert np.all(a[~inside] == 2.0)
    assert table.units == {"a": "m/s2", "b": "N"}


def test_mf4_reader_leaves_unused_channels_on_disk(tmp_path: Path) -> None:
    from asammdf import MDF, Signal

    n, channels = 100_000, 40
    t = np.arange(n) * 1e-3
    path = tmp_path / "rig.mf4"
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.full(n, float(i)), t, name=f"ch{i}", unit="V") for i in range(channels)])
    mdf.save(str(path))
    mdf.close()
    data_bytes = n * 8 * (channels + 1)  # 32.8 MB of samples and time
    tracemalloc.start()
    table = load_mf4(path, ["ch7"])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert list(table.columns) == ["ch7"] and np.all(table.columns["ch7"] == 7.0)
    # Measured: 10.7 MB peak here (1 MiB read fragments + the two 0.8 MB result vectors), 12.8 MB for
    # a 66 MB file; reading every channel peaks at 104 MB. A third of the data bounds it with margin.
    assert peak < data_bytes / 3, peak


@pytest.mark.parametrize("fmt", LOADERS)
def test_missing_channel_named(tmp_path: Path, fmt: str) -> None:
    path = _written(tmp_path, fmt)
    with pytest.raises(BadInput, match=rf"^{path}: ground\.jerk: no such channel \(the file has .*ground\.acc"):
        LOADERS[fmt](path, ["ground.jerk"])


@pytest.mark.parametrize("fmt", LOADERS)
def test_non_monotonic_time_refused(tmp_path: Path, fmt: str) -> None:
    t = T.copy()
    t[500], t[501] = t[501], t[500]
    path = tmp_path / f"back.{fmt}"
    if fmt == "mat":
        write_mat(path, t, COLS, INFO)
    elif fmt == "parquet":
        write_parquet(path, t, COLS, INFO, "rig")
    else:
        from asammdf import MDF, Signal

        mdf = MDF(version="4.10")
        mdf.append([Signal(COLS["ground.acc"], t, name="ground.acc")])
        mdf.save(str(path))
        mdf.close()
    with pytest.raises(BadInput, match=r"time.* not monotonic.* sample 501") as exc:
        LOADERS[fmt](path, ["ground.acc"])
    assert str(exc.value).startswith(str(path)) and "\n" not in str(exc.value)


def test_repeated_time_stamp_is_kept_as_a_discontinuity(tmp_path: Path) -> None:
    t = np.array([0.0, 0.5, 0.5, 1.0])
    path = tmp_path / "step.parquet"
    write_parquet(path, t, {"u": np.array([0.0, 0.0, 1.0, 1.0])}, [Column("u", None, "", None, "u", "input")], "s")
    np.testing.assert_array_equal(load_parquet(path).time, t)


@pytest.mark.parametrize("fmt", LOADERS)
def test_truncated_file_refused(tmp_path: Path, fmt: str) -> None:
    path = _written(tmp_path, fmt)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(BadInput, match=rf"^{path}: not a readable") as exc:
        LOADERS[fmt](path, ["ground.acc"])
    assert "\n" not in str(exc.value)


def test_wrong_layout_refused(tmp_path: Path) -> None:
    path = tmp_path / "nothing.mat"
    scipy.io.savemat(str(path), {"x": np.arange(3.0), "y": np.arange(3.0)})
    with pytest.raises(BadInput, match=r"nothing\.mat: expected a 'time' vector or exactly one matrix"):
        load_mat(path)
    path = tmp_path / "other.mat"
    scipy.io.savemat(str(path), {"Aclass": np.array(["Adymosim", "1.4", "", "binTrans"])}, format="4")
    with pytest.raises(BadInput, match=r"other\.mat: Aclass: not a result file"):
        load_mat(path)
    path = tmp_path / "text.mf4"
    path.write_text("time,acc\n0,1\n")
    with pytest.raises(BadInput, match=r"text\.mf4: not a readable MDF file"):
        load_mf4(path, ["acc"])


def test_unit_mismatch_refused() -> None:
    check_unit(Path("rec.mf4"), "acc", "m/s2", "m/s2")
    check_unit(Path("rec.mf4"), "acc", None, "m/s2")  # a record without units is taken as it is
    with pytest.raises(BadInput, match=r"^rec\.mf4: acc: recorded in 'g', but the input it drives is in 'm/s2'$"):
        check_unit(Path("rec.mf4"), "acc", "g", "m/s2")
