"""Measured records as tables: readers of MAT (the Dymola/OpenModelica result layout, or plain
matrices with a named time vector), ASAM MDF 4 (`.mf4`, what ControlDesk writes) and Parquet.

Each reader has the signature of the `table` disturbance's loader, `load_x(path, columns=None) ->
Table`, and reads only the columns asked for (an MF4 file of a rig run holds hundreds of channels;
asammdf is told which ones to load, Parquet reads only those column chunks). What a reader refuses
(wrong layout, a missing channel, non-monotonic or non-finite time, a truncated file) is one
BadInput line naming the file and the channel. Resampling onto the master's grid is the `table`
kind's job (its linear/hold rules); units are handed on in `Table.units` for its unit check.
"""

from __future__ import annotations

import gc
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.signals.tables import Table, check_mat_sizes, read_mat, register_reader

TIME_NAMES = ("time", "Time", "t")  # what a result layout or a Parquet table calls its time


def check_table(path: Path, table: Table) -> Table:
    """Refuse a table the `table` semantics cannot replay: time must be finite and never decrease
    (a repeated time stamp is a discontinuity), and every value finite."""
    t = table.time
    if len(t) == 0:
        raise BadInput(f"{path}: time: no samples")
    if not np.all(np.isfinite(t)):
        raise BadInput(f"{path}: time: non-finite value at sample {int(np.argmin(np.isfinite(t)))}")
    back = np.flatnonzero(np.diff(t) < 0)
    if len(back):
        i = int(back[0]) + 1
        raise BadInput(f"{path}: time: not monotonic, {t[i]:.17g} at sample {i} after {t[i - 1]:.17g}")
    for name, v in table.columns.items():
        if len(v) != len(t):
            raise BadInput(f"{path}: {name}: {len(v)} samples for {len(t)} time stamps (truncated file?)")
        bad = np.flatnonzero(~np.isfinite(v))
        if len(bad):
            raise BadInput(f"{path}: {name}: non-finite value at sample {int(bad[0])} (t = {t[bad[0]]:.17g})")
    return table


def _missing(path: Path, name: str, have: Sequence[str]) -> BadInput:
    listed = ", ".join(list(have)[:12]) + (", ..." if len(have) > 12 else "")
    return BadInput(f"{path}: {name}: no such channel (the file has {listed or 'none'})")


# -- MAT ---------------------------------------------------------------------------------------


def _strings(m: np.ndarray, transposed: bool) -> list[str]:
    """The layout's char matrix as strings (one per column when transposed, else one per row)."""
    chars = np.atleast_2d(m)
    chars = chars if not transposed else chars.T
    return ["".join(row).rstrip() for row in chars]


_UNIT = re.compile(r"\[([^\]|]*)(?:\|[^\]]*)?\]\s*$")


def _mat_result(path: Path, d: dict, columns: Sequence[str] | None) -> Table:
    aclass = _strings(d["Aclass"], transposed=False)
    transposed = len(aclass) > 3 and aclass[3] == "binTrans"
    if aclass[0] != "Atrajectory" or len(aclass) < 4 or aclass[3] not in ("binTrans", "binNormal"):
        raise BadInput(f"{path}: Aclass: not a result file ({' / '.join(aclass)}; expected Atrajectory, binTrans)")
    for key in ("name", "dataInfo", "data_2"):
        if key not in d:
            raise BadInput(f"{path}: {key}: missing from the result layout (truncated or not a result file)")
    names = _strings(d["name"], transposed)
    descs = _strings(d["description"], transposed) if "description" in d else [""] * len(names)
    info = np.atleast_2d(d["dataInfo"])
    info = info.T if transposed else info
    data = {k: (np.atleast_2d(d[k]).T if transposed else np.atleast_2d(d[k])) for k in ("data_1", "data_2") if k in d}
    if info.shape[0] != len(names):
        raise BadInput(f"{path}: dataInfo: {info.shape[0]} rows for {len(names)} names")
    index = {n: i for i, n in enumerate(names)}
    if len(index) != len(names):
        twice = next(n for i, n in enumerate(names) if index[n] != i)
        raise BadInput(f"{path}: {twice}: the name appears twice in the result file; give each variable its own")
    time_name = next((n for n in names if n in TIME_NAMES), names[0])

    def column(name: str) -> np.ndarray:
        which, col = int(info[index[name], 0]), int(info[index[name], 1])
        m = data["data_2"] if which in (0, 2) else data.get("data_1")
        if m is None or not 1 <= abs(col) <= m.shape[1]:
            raise BadInput(f"{path}: {name}: dataInfo points at column {col} of data_{which or 2}, which is not there")
        if m.dtype.kind not in "biuf":
            raise BadInput(f"{path}: {name}: data_{which or 2} holds {m.dtype} values; a table column is real numbers")
        values = np.sign(col) * m[:, abs(col) - 1].astype(np.float64)
        # A data_1 (constant) variable holds its first/last value only: spread it over the time vector.
        return values if which != 1 else np.full(data["data_2"].shape[0], values[0])

    wanted = [n for n in names if n != time_name] if columns is None else list(columns)
    for n in wanted:
        if n not in index:
            raise _missing(path, n, names)
    units = {}
    for n in [*wanted, time_name]:
        m = _UNIT.search(descs[index[n]])
        units[n] = m.group(1).strip() or None if m else None
    time_unit = units.pop(time_name)
    return check_table(path, Table(path, column(time_name), {n: column(n) for n in wanted}, units,
                                   available=[n for n in names if n != time_name], time_unit=time_unit))


def load_mat(path: Path, columns: Sequence[str] | None = None) -> Table:
    """A `.mat` file: the Dymola/OpenModelica result layout (units from the `[unit]` of its
    descriptions), else what `tables.read_mat` reads (a `time` vector and equally long vectors, or
    one matrix whose first column is time)."""
    import scipy.io

    path = Path(path)
    check_mat_sizes(path)  # from the headers, before anything is inflated
    try:
        d = scipy.io.loadmat(str(path), chars_as_strings=False)
    except (ValueError, TypeError, OSError, EOFError, IndexError) as exc:
        why = " ".join(str(exc).split()) or type(exc).__name__
        raise BadInput(f"{path}: not a readable MAT file ({why})") from None
    if "Aclass" in d:
        return _mat_result(path, d, columns)
    return check_table(path, read_mat(path, columns))


# -- MF4 ---------------------------------------------------------------------------------------


def _open_mdf(path: Path, columns: Sequence[str] | None) -> Any:
    from asammdf import MDF

    why = None
    hook = sys.unraisablehook
    # A half-built asammdf object complains from its __del__ (to stderr, not as an exception) when
    # the file is damaged; that noise would break the one-line error.
    sys.unraisablehook = lambda unraisable: None
    try:
        mdf = MDF(str(path), channels=list(columns) if columns is not None else None)
    except Exception as exc:  # noqa: BLE001 - asammdf raises many kinds on a damaged file
        why = " ".join(str(exc).split())[:200] or type(exc).__name__
    finally:
        gc.collect()
        sys.unraisablehook = hook
    if why is not None:
        raise BadInput(f"{path}: not a readable MDF file ({why}; truncated or not MDF?)")
    # Read data blocks in 1 MiB pieces, keeping only the wanted channels of each: the memory is
    # bounded by the fragment, not the file (measured 10.7 MB for 33 MB, 12.8 MB for 66 MB; docs/signals.md).
    mdf.configure(read_fragment_size=2**20)
    return mdf


def load_mf4(path: Path, columns: Sequence[str] | None = None) -> Table:
    """Channels of an ASAM MDF file by name. With `columns`, asammdf loads only those channels' data
    (plus their masters). Channels of different rasters are joined on the union of their time
    stamps by linear interpolation, which leaves each channel's piecewise-linear signal unchanged."""
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: file not found")
    mdf = _open_mdf(path, columns)
    try:
        masters = {mdf.groups[g].channels[i].name for g, i in mdf.masters_db.items()}
        present = [n for n in mdf.channels_db if n not in masters]
        wanted = present if columns is None else list(columns)
        signals = {}
        declared = 0
        for name in wanted:
            where = mdf.channels_db.get(name)
            if not where:
                raise _missing(path, name, _channel_names(path) if columns is not None else present)
            if len({g for g, _ in where}) > 1:
                raise BadInput(f"{path}: {name}: channel is in {len(where)} channel groups; "
                               "keep one group per record")
            # the channel and its time stamps, 8 bytes a sample, from the group's declared sample count
            declared += 16 * int(mdf.groups[where[0][0]].channel_group.cycles_nr)
            if declared > MAX_DECODED_BYTES:
                raise BadInput(f"{path}: {name}: the channels asked for declare more than "
                               f"{MAX_DECODED_BYTES >> 20} MiB of samples (the most a table may take)")
            try:
                signals[name] = mdf.get(name, *where[0])
            except Exception as exc:  # noqa: BLE001 - a truncated data block fails inside asammdf
                raise BadInput(f"{path}: {name}: cannot read its samples ({' '.join(str(exc).split())[:160]})") \
                    from None
    finally:
        mdf.close()
    if not signals:
        raise BadInput(f"{path}: no channels")
    return check_table(path, _join(path, signals))


def _channel_names(path: Path) -> list[str]:
    """Every channel of the file but the masters (the error message's list; metadata only)."""
    mdf = _open_mdf(path, None)
    try:
        masters = {mdf.groups[g].channels[i].name for g, i in mdf.masters_db.items()}
        return [n for n in mdf.channels_db if n not in masters]
    finally:
        mdf.close()


def _join(path: Path, signals: dict) -> Table:
    first = next(iter(signals.values()))
    same = all(len(s.timestamps) == len(first.timestamps) and np.array_equal(s.timestamps, first.timestamps)
               for s in signals.values())
    for name, s in signals.items():
        if s.samples.dtype.kind not in "fiub":
            raise BadInput(f"{path}: {name}: channel holds {s.samples.dtype} values, not numbers")
        if len(s.timestamps) and np.any(np.diff(s.timestamps) < 0):
            i = int(np.flatnonzero(np.diff(s.timestamps) < 0)[0]) + 1
            raise BadInput(f"{path}: {name}: time not monotonic at sample {i} ({s.timestamps[i]:.17g} after "
                           f"{s.timestamps[i - 1]:.17g})")
    time = np.asarray(first.timestamps, dtype=np.float64) if same else \
        np.unique(np.concatenate([s.timestamps for s in signals.values()]).astype(np.float64))
    cols = {n: np.asarray(s.samples, dtype=np.float64) if same else
            np.interp(time, s.timestamps, s.samples.astype(np.float64)) for n, s in signals.items()}
    return Table(path, time, cols, {n: (s.unit or None) for n, s in signals.items()})


# -- Parquet -----------------------------------------------------------------------------------


def _parquet_schema(path: Path) -> Any:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return pq.read_schema(str(path))
    except (pa.ArrowException, OSError) as exc:
        raise BadInput(f"{path}: not a readable Parquet file ({' '.join(str(exc).split())[:200]})") from None


#: Most bytes the decoded columns of a Parquet or MF4 record may take (8 bytes per value), checked
#: from the file's metadata (row counts) before any page is decompressed or decoded: a few MB of
#: run-length encoded or deflated pages can declare gigabytes.
MAX_DECODED_BYTES = 1 << 30


def _check_parquet_size(path: Path, n_columns: int) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        rows = pq.ParquetFile(str(path)).metadata.num_rows
    except (pa.ArrowException, OSError) as exc:
        raise BadInput(f"{path}: not a readable Parquet file ({' '.join(str(exc).split())[:200]})") from None
    if rows * n_columns * 8 > MAX_DECODED_BYTES:
        raise BadInput(f"{path}: declares {rows} rows; {n_columns} columns of them would take more than "
                       f"{MAX_DECODED_BYTES >> 20} MiB (the most a table may take)")


def load_parquet(path: Path, columns: Sequence[str] | None = None) -> Table:
    """A Parquet table: a `time` column (else the first column) and the columns asked for; units
    from each field's `unit` metadata (as `pvi-cosim run --format parquet` writes them)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    schema = _parquet_schema(path)
    names = list(schema.names)
    if not names:
        raise BadInput(f"{path}: time: the table has no columns")
    time_name = next((n for n in TIME_NAMES if n in names), names[0])
    wanted = [n for n in names if n != time_name] if columns is None else list(columns)
    for n in wanted:
        if n not in names:
            raise _missing(path, n, [x for x in names if x != time_name])
    _check_parquet_size(path, len(wanted) + 1)
    try:
        table = pq.read_table(str(path), columns=[time_name, *wanted])
    except (pa.ArrowException, OSError, MemoryError) as exc:
        raise BadInput(f"{path}: cannot read its columns ({' '.join(str(exc).split())[:200]})") from None

    def values(name: str) -> np.ndarray:
        col = table.column(name)
        if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type) or pa.types.is_boolean(col.type)):
            raise BadInput(f"{path}: {name}: column holds {col.type} values, not numbers")
        if col.null_count:
            raise BadInput(f"{path}: {name}: {col.null_count} missing (null) values")
        return col.to_numpy().astype(np.float64)

    def unit(name: str) -> str | None:
        meta = schema.field(name).metadata or {}
        try:
            return meta.get(b"unit", b"").decode() or None
        except UnicodeDecodeError:
            raise BadInput(f"{path}: {name}: its 'unit' metadata is not UTF-8 text") from None

    return check_table(path, Table(path, values(time_name), {n: values(n) for n in wanted},
                                   {n: unit(n) for n in wanted}, available=[n for n in names if n != time_name],
                                   time_unit=unit(time_name)))


def available_columns(path: Path) -> list[str] | None:
    """The signal columns of an MF4 or Parquet file from its metadata alone (no samples read);
    None for the formats that are read whole (CSV, MAT). BadInput for an unreadable file."""
    suffix = Path(path).suffix.lower()
    if suffix in (".mf4", ".mdf"):
        return _channel_names(Path(path))
    if suffix == ".parquet":
        names = _parquet_schema(Path(path)).names
        time_name = next((n for n in TIME_NAMES if n in names), names[0] if names else None)
        return [n for n in names if n != time_name]
    return None


#: Readers by file extension; `tables.load_table` (the `table` kind, `simulate --input-file`) reads
#: them too once this module is imported (signals.table_kind does).
READERS = {".mat": load_mat, ".mf4": load_mf4, ".mdf": load_mf4, ".parquet": load_parquet}
for _ext, _reader in READERS.items():
    register_reader(_ext, _reader)


def check_unit(path: Path, column: str, unit: str | None, expected: str | None, same: object = None) -> None:
    """Refuse a recorded unit that differs from the FMU input's (`same(a, b)`: the unit comparison,
    default string equality); a record without a unit is taken as it is."""
    if unit is None or expected is None:
        return
    if not (same(unit, expected) if callable(same) else unit == expected):
        raise BadInput(f"{path}: {column}: recorded in {unit!r}, but the input it drives is in {expected!r}")
