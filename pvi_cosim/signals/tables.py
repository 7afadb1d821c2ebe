"""Tables of signals over time (the `table` disturbance kind and `simulate --input-file`).

`load_table(path, columns=None)` reads a file whose first column is time, by its extension
(`READERS`: `.csv`, `.mat`; other formats register a reader with `register_reader`). Every reader
returns a `Table`; `load_table` then checks it the same way for every format: finite values,
non-decreasing time, a time stamp repeated at most once (a discontinuity), requested columns present.
Problems are `BadInput` naming the file, the row and the column.

`Table.sample` gives a column on a time grid with the FMI cross-check conventions that fmpy's
`Input` follows: linear interpolation or hold between samples, the end values held outside, and at a
repeated time stamp the left value before the instant and the right value from it on.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core import si_units
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import MAX_CSV_BYTES, MAX_CSV_FIELD, MAX_MAGNITUDE, number_problem, parse_number

#: Integer ranges of the FMI integer types (Enumeration: FMI 2.0 stores it as Integer, 3.0 as Int64).
INT_RANGES: dict[str, tuple[int, int]] = {
    "Integer": (-2**31, 2**31 - 1), "Enumeration": (-2**63, 2**63 - 1),
    "Int8": (-2**7, 2**7 - 1), "UInt8": (0, 2**8 - 1), "Int16": (-2**15, 2**15 - 1),
    "UInt16": (0, 2**16 - 1), "Int32": (-2**31, 2**31 - 1), "UInt32": (0, 2**32 - 1),
    "Int64": (-2**63, 2**63 - 1), "UInt64": (0, 2**64 - 1),
}
FLOAT_TYPES = {"Real", "Float64", "Float32"}


@dataclass
class Table:
    """Signals over time: `time` (float64, non-decreasing) and equally long columns by name.

    Columns keep their type: float64, int64 (uint64 beyond the int64 range) or bool. `rows[i]` is the
    row number in the file of sample i (for messages); `units` a column's unit where the file says it.
    """

    path: Path
    time: np.ndarray
    columns: dict[str, np.ndarray]
    units: dict[str, str | None] = field(default_factory=dict)
    rows: np.ndarray | None = None
    #: every signal column the file has (a reader may convert only the requested ones)
    available: list[str] | None = None
    #: the time column's unit where the file gives one (`load_table` converts it to seconds)
    time_unit: str | None = None

    def row(self, i: int) -> int:
        return int(self.rows[i]) if self.rows is not None else i + 1

    def sample(self, name: str, t: np.ndarray, hold: bool = False) -> np.ndarray:
        """Column `name` on the time grid `t`, held or linearly interpolated (as float64).

        The caller decides from the driven variable, as fmpy does: Integer, Boolean and
        Enumeration inputs (and discrete Real ones) are held, a column's own type does not matter
        (`0,1,5` in a CSV is an integer column that may drive a Real input). An event within fmpy's
        `isclose` of a grid time counts as reached there.
        """
        values = self.columns[name]
        time = self.time
        t = np.asarray(t, dtype=float)
        below = np.searchsorted(time, t, side="right") - 1  # last sample with time <= t
        reached = _snap(time, t, below)
        if hold:
            return values[np.clip(reached, 0, len(time) - 1)]
        values = values.astype(float)
        out = np.empty(len(t), dtype=float)
        # A repeated stamp just above t (within isclose): the right value, as at the instant itself.
        last = len(time) - 1
        repeated = np.zeros(len(time), dtype=bool)
        repeated[1:] = time[1:] == time[:-1]  # sample j has the same stamp as j - 1
        event = (reached > below) & repeated[np.clip(reached, 0, last)]
        j = np.where(event, reached, below)
        lo, hi = j < 0, j >= last
        mid = ~(lo | hi | event)
        out[lo] = values[0]
        out[hi] = values[-1]
        out[event] = values[j[event]]
        k = j[mid]
        t0, t1 = time[k], time[k + 1]
        # fmpy's weights, so that the same table gives the same bits as fmpy.simulate_fmu.
        w0 = (t1 - t[mid]) / (t1 - t0)
        out[mid] = w0 * values[k] + (1 - w0) * values[k + 1]
        return out


def _snap(time: np.ndarray, t: np.ndarray, below: np.ndarray) -> np.ndarray:
    """Advance `below` over the samples within math.isclose of t (fmpy's test for "reached").

    The samples after `below` are all above t, so "within isclose" holds for a leading run of them
    and for none after it: a binary search per grid point finds the run's end in log2(n) vectorised
    passes, whatever the number of near-equal stamps (a walk one sample per pass was quadratic)."""
    n = len(time)
    lo, hi = below.copy(), np.full(len(t), n)

    def close(m: np.ndarray) -> np.ndarray:
        tm = time[m]
        return np.abs(tm - t) <= 1e-9 * np.maximum(np.abs(tm), np.abs(t))

    while True:
        open_ = hi - lo > 1
        if not open_.any():
            return lo
        mid = np.where(open_, (lo + hi) // 2, np.maximum(lo, 0))
        ok = open_ & close(mid)
        lo = np.where(ok, mid, lo)
        hi = np.where(open_ & ~ok, mid, hi)


Reader = Callable[[Path, "Sequence[str] | None"], Table]
READERS: dict[str, Reader] = {}


def register_reader(extension: str, reader: Reader) -> None:
    """Make `load_table` read files ending in `extension` (e.g. ".parquet") with `reader`."""
    READERS[extension.lower()] = reader


def load_table(path: Path | str, columns: Sequence[str] | None = None) -> Table:
    """Read and check a table; `columns` limits it to those (each must exist)."""
    path = Path(path)
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        raise BadInput(f"{path}: unknown table format '{path.suffix}' (known: {', '.join(sorted(READERS))})")
    if not path.is_file():
        raise BadInput(f"{path}: table file not found")
    table = reader(path, columns)
    _time_in_seconds(table)
    if columns is not None:
        missing = [c for c in columns if c not in table.columns]
        if missing:
            have = table.available if table.available is not None else list(table.columns)
            raise BadInput(f"{path}: column '{missing[0]}' not found (columns: {', '.join(have)})")
        table.columns = {c: table.columns[c] for c in columns}
    _check(table)
    return table


def _time_in_seconds(table: Table) -> None:
    """Convert a time column given in another unit of time (`time [ms]`) to seconds through the unit
    rules (`pvi_cosim.core.si_units`); refuse a unit that is not one of time."""
    unit = table.time_unit
    if not unit:
        return
    match = si_units.compare(unit, "s")
    if match.kind == "factor":
        table.time = table.time * match.factor
    elif match.kind != "same":
        why = match.detail if match.kind == "unknown" else f"{unit!r} is not a unit of time ({match.detail})"
        raise BadInput(f"{table.path}: column 'time': {why}; give time in s (or ms, min, h)")
    table.time_unit = None


def _check(table: Table) -> None:
    p, time = table.path, table.time
    if len(time) == 0:
        raise BadInput(f"{p}: the table has no rows")
    for name, col in [("time", time), *table.columns.items()]:
        if len(col) != len(time):
            raise BadInput(f"{p}: column '{name}' has {len(col)} values, time has {len(time)}")
        if col.dtype.kind == "f":  # the number rule (MAT files too); integer columns are range-checked
            bad = np.flatnonzero(~(np.abs(col) <= MAX_MAGNITUDE))
            if bad.size:
                i = int(bad[0])
                raise BadInput(f"{p}: row {table.row(i)}, column '{name}': {number_problem(float(col[i]))}")
    back = np.flatnonzero(np.diff(time) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise BadInput(f"{p}: row {table.row(i)}, column 'time': time goes back ({time[i - 1]:g} -> {time[i]:g}); "
                       "time must not decrease")
    triple = np.flatnonzero((time[2:] == time[1:-1]) & (time[1:-1] == time[:-2]))
    if triple.size:
        i = int(triple[0]) + 2
        raise BadInput(f"{p}: row {table.row(i)}, column 'time': time {time[i]:g} appears three times; "
                       "a discontinuity is one repeated time stamp")


def check_fits(table: Table, column: str, fmi_type: str, where: str) -> None:
    """Refuse a column whose values do not fit an FMU variable of `fmi_type` (named by `where`)."""
    col = table.columns[column]
    prefix = f"{table.path}: column '{column}'"
    if fmi_type in FLOAT_TYPES:
        return
    if fmi_type == "Boolean":
        bad = np.flatnonzero((col != 0) & (col != 1))
        if bad.size:
            raise BadInput(f"{table.path}: row {table.row(int(bad[0]))}, column '{column}': {col[bad[0]]} is not a "
                           f"Boolean (0/1, true/false) for {where}")
        return
    if fmi_type not in INT_RANGES:
        raise BadInput(f"{prefix}: {where} is {fmi_type}, which a table cannot drive")
    low, high = INT_RANGES[fmi_type]
    for i, v in enumerate(col.tolist()):
        if float(v) != math.floor(float(v)) or not low <= int(v) <= high:
            raise BadInput(f"{table.path}: row {table.row(i)}, column '{column}': {v} does not fit {where} "
                           f"({fmi_type}, integers {low}..{high})")


# ---- CSV ----

_INT = re.compile(r"[+-]?\d+\Z")
_HEADER_UNIT = re.compile(r"(.*?)\s*\[([^\]]*)\]\Z")


#: Rows converted to arrays at a time: the text of at most this many rows is held as Python strings.
CSV_CHUNK_ROWS = 1 << 16


def _csv_lines(path: Path, fh: Any, numbers: list[int]) -> Iterator[str]:
    """The file's lines without comments and blank lines; `numbers` gets each one's line number."""
    for n, line in enumerate(fh, start=1):
        if line.strip() and not line.lstrip().startswith("#"):
            numbers.append(n)
            yield line


def read_csv(path: Path, columns: Sequence[str] | None = None) -> Table:
    """A comma-separated file: a header row (`name` or `name [unit]`), then numbers; the first
    column is time. Lines starting with `#` and blank lines are skipped. Integers stay integers,
    `true`/`false` are booleans.

    The file is read as a stream and converted to arrays every CSV_CHUNK_ROWS rows, so memory is
    about 8 bytes per value kept (plus one chunk's text), not the Python objects of the whole file."""
    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise BadInput(f"{path}: {size} bytes, more than a table may be ({MAX_CSV_BYTES})")
    numbers: list[int] = []
    with open(path, encoding="utf-8", newline="") as fh:
        reader = _Records(path, _csv_lines(path, fh, numbers), numbers)
        try:
            names, units, wanted = _csv_header(path, reader, numbers, columns)
            chunks = _csv_chunks(path, reader, numbers, names, wanted)
        except UnicodeDecodeError as exc:
            raise BadInput(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        except csv.Error:  # never quote the file: its content is not ours to echo
            row = numbers[-1] if numbers else 1
            raise BadInput(f"{path}: row {row}: not a CSV row (a field longer than {MAX_CSV_FIELD} characters, "
                           "or a stray quote)") from None
    rows = np.concatenate([r for r, _ in chunks]) if chunks else np.zeros(0, dtype=np.int64)
    keep = [k for k, n in enumerate(names) if k == 0 or n in wanted]
    merged = {names[k]: _merge(path, names[k], [c[i] for _, c in chunks], [r for r, _ in chunks])
              for i, k in enumerate(keep)}
    time = merged.pop(names[0]).astype(float)
    return Table(path, time, merged, {n: units[n] for n in merged}, rows, names[1:], time_unit=units[names[0]])


class _Records:
    """The CSV records of the filtered lines, each checked to fit on one line."""

    def __init__(self, path: Path, lines: Iterator[str], numbers: list[int]) -> None:
        self.path, self.numbers = path, numbers
        self.reader = csv.reader(lines)
        self.lines = 0

    def __iter__(self) -> Iterator[list[str]]:
        return self

    def __next__(self) -> list[str]:
        row = next(self.reader)
        if self.reader.line_num != self.lines + 1:  # a quoted field held a line break
            raise BadInput(f"{self.path}: row {self.numbers[self.lines]}: a quoted field runs over the end of "
                           "the line; a table's names and values fit on one line")
        self.lines = self.reader.line_num
        return row


def _csv_header(path: Path, reader: Any, numbers: list[int],
                columns: Sequence[str] | None) -> tuple[list[str], dict[str, str | None], set[str]]:
    header_row = next(reader, None)
    if header_row is None:
        raise BadInput(f"{path}: empty table (a header row and at least one data row are needed)")
    names: list[str] = []
    units: dict[str, str | None] = {}
    for cell in header_row:
        m = _HEADER_UNIT.match(cell.strip())
        name, unit = (m.group(1), m.group(2).strip() or None) if m else (cell.strip(), None)
        if not name or name in units:
            raise BadInput(f"{path}: row {numbers[0]}: column name '{name}' is empty or repeated")
        names.append(name)
        units[name] = unit
    if len(names) < 2:
        raise BadInput(f"{path}: row {numbers[0]}: a time column and at least one signal column are needed")
    return names, units, set(columns) if columns is not None else set(names[1:])


def _csv_chunks(path: Path, reader: Any, numbers: list[int], names: list[str],
                wanted: set[str]) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """The data rows as (row numbers, [one array per kept column]) per chunk."""
    keep = [k for k, n in enumerate(names) if k == 0 or n in wanted]
    chunks: list[tuple[np.ndarray, list[np.ndarray]]] = []
    cells: list[list[str]] = [[] for _ in keep]
    row_nos: list[int] = []

    def flush() -> None:
        rows = np.array(row_nos, dtype=np.int64)
        chunks.append((rows, [_column(path, names[k], cells[i], rows) for i, k in enumerate(keep)]))
        for c in cells:
            c.clear()
        row_nos.clear()

    for row in reader:
        if len(row) != len(names):
            raise BadInput(f"{path}: row {numbers[-1]}: {len(row)} values, the header has {len(names)}")
        row_nos.append(numbers[-1])
        for i, k in enumerate(keep):
            cells[i].append(row[k].strip())
        if len(row_nos) >= CSV_CHUNK_ROWS:
            flush()
    if row_nos:
        flush()
    return chunks


def _merge(path: Path, name: str, parts: list[np.ndarray], rows: list[np.ndarray]) -> np.ndarray:
    """One column from its chunks: the type the whole column has (as if read in one piece)."""
    if not parts:
        return np.zeros(0)
    kinds = {p.dtype.kind for p in parts}
    if len(kinds) == 1 and (kinds != {"u"} or all(p.dtype == parts[0].dtype for p in parts)):
        return np.concatenate(parts)
    if kinds <= {"i", "u"}:
        return np.concatenate([p.astype(np.uint64) for p in parts]) if all(
            p.dtype.kind == "u" or not (p < 0).any() for p in parts) else _as_floats(path, name, parts, rows)
    return _as_floats(path, name, parts, rows)


def _as_floats(path: Path, name: str, parts: list[np.ndarray], rows: list[np.ndarray]) -> np.ndarray:
    """A column whose chunks read as different types: numbers throughout (the number rule), as a
    column read in one piece would be; `true`/`false` among numbers is refused."""
    for p, r in zip(parts, rows, strict=True):
        if p.dtype.kind == "b":
            raise BadInput(f"{path}: row {r[0]}, column '{name}': true/false among numbers")
        if p.dtype.kind in "iu":
            bad = np.flatnonzero(np.abs(p.astype(float)) > MAX_MAGNITUDE)
            if bad.size:
                raise BadInput(f"{path}: row {r[bad[0]]}, column '{name}': "
                               f"{number_problem(float(p[bad[0]]))}")
    return np.concatenate([p.astype(float) for p in parts])


def _column(path: Path, name: str, cells: list[str], rows: np.ndarray) -> np.ndarray:
    lowered = [c.lower() for c in cells]
    if lowered and all(c in ("true", "false") for c in lowered):
        return np.array([c == "true" for c in lowered], dtype=bool)
    if all(_INT.match(c) for c in cells):
        ints = [int(c) for c in cells]
        if all(-2**63 <= v < 2**63 for v in ints):
            return np.array(ints, dtype=np.int64)
        if all(0 <= v < 2**64 for v in ints):
            return np.array(ints, dtype=np.uint64)
    values = np.empty(len(cells))
    for i, c in enumerate(cells):
        try:
            values[i] = parse_number(c)
        except ValueError as exc:  # the number rule (pvi_cosim.core.limits); the cell is not quoted
            raise BadInput(f"{path}: row {rows[i]}, column '{name}': {exc}") from None
    return values


register_reader(".csv", read_csv)


# ---- MAT (scipy.io) ----

#: Most bytes the variables of a MAT table may declare (checked from the file's headers with
#: scipy's `whosmat` before any variable is inflated: a compressed MAT element can hold gigabytes).
MAX_MAT_BYTES = 512 << 20
_MAT_CLASSES = {"double": 8, "single": 4, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4,
                "uint32": 4, "int64": 8, "uint64": 8, "logical": 1, "char": 4}


def check_mat_sizes(path: Path) -> None:
    """Refuse a MAT file whose variables declare more than MAX_MAT_BYTES in all, or hold what a table
    cannot (cells, structs, objects, sparse matrices), from its headers alone."""
    from scipy.io import whosmat

    try:
        listed = whosmat(str(path))
    except Exception as exc:  # noqa: BLE001 - scipy raises ValueError, TypeError, ... on a file that is not MAT
        raise BadInput(f"{path}: not a readable MAT file ({' '.join(str(exc).split())[:200]})") from None
    total = 0
    for name, shape, cls in listed:
        if cls == "cell" and name == "names":  # column names as a cell array of strings
            total += math.prod(shape) * 256
            continue
        if cls not in _MAT_CLASSES:
            raise BadInput(f"{path}: column '{name}': a MAT {cls} variable; a table holds numeric vectors "
                           "(a 'time' vector and signals, or one matrix)")
        total += math.prod(shape) * _MAT_CLASSES[cls]
        if total > MAX_MAT_BYTES:
            raise BadInput(f"{path}: its variables declare more than {MAX_MAT_BYTES >> 20} MiB of data "
                           f"(at '{name}', {'x'.join(map(str, shape))} {cls}), more than a table may hold")


def _mat_problem(v: object) -> str | None:
    """Why the MAT variable `v` cannot be a table column (None if it can)."""
    if not isinstance(v, np.ndarray):
        return f"a {type(v).__name__}, not a numeric vector"
    if v.dtype.kind == "c":
        return "complex values; a table column is real"
    if v.dtype.kind not in "biuf":
        return "text or cells, not numbers" if v.dtype.kind in "USO" else f"{v.dtype} values, not numbers"
    return None


def read_mat(path: Path, columns: Sequence[str] | None = None) -> Table:
    """A MATLAB file with a `time` vector and equally long vectors (each a column, in file order),
    or one matrix whose first column is time, named by a `names` string array if present.

    A column that cannot be used (complex, text, a cell, a matrix where a vector belongs), a
    repeated name and a time that is not a real vector are errors naming the file and the column."""
    from scipy.io import loadmat

    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise BadInput(f"{path}: {size} bytes, more than a table may be ({MAX_CSV_BYTES})")
    check_mat_sizes(path)
    try:
        data = loadmat(str(path), squeeze_me=True)
    except Exception as exc:  # scipy raises ValueError, TypeError, ... on a file that is not MAT
        raise BadInput(f"{path}: not a readable MAT file ({exc})") from None
    data = {k: v for k, v in data.items() if not k.startswith("__")}
    wanted = None if columns is None else set(columns)
    if "time" in data:
        time = _mat_time(path, data.pop("time"))
        # a lone text (a label, a comment) is the file's metadata unless a column of that name is asked for
        available = [k for k, v in data.items() if not isinstance(v, str)]
        cols = {k: _mat_vector(path, k, v) for k, v in data.items()
                if (k in wanted if wanted is not None else k in available)}
    else:
        names = _mat_names(path, data.pop("names")) if "names" in data else None
        mats = [(k, v) for k, v in data.items() if isinstance(v, np.ndarray) and v.ndim == 2]
        if len(mats) != 1:
            raise BadInput(f"{path}: expected a 'time' vector or exactly one matrix (time in its first column)")
        key, mat = mats[0]
        if names is None:
            names = ["time", *(f"{key}_{j}" for j in range(1, mat.shape[1]))]
        if len(names) != mat.shape[1]:
            raise BadInput(f"{path}: 'names' has {len(names)} entries, '{key}' has {mat.shape[1]} columns")
        time = _mat_time(path, mat[:, 0], names[0])
        available = names[1:]
        cols = {n: _mat_vector(path, n, mat[:, j]) for j, n in enumerate(names)
                if j and (wanted is None or n in wanted)}
    return Table(path, time, cols, dict.fromkeys(cols), available=available)


def _mat_names(path: Path, v: object) -> list[str]:
    arr = np.atleast_1d(np.asarray(v))
    if arr.dtype.kind not in "USO" or arr.ndim != 1:
        raise BadInput(f"{path}: column 'names': expected a list of column names (a char or cell array)")
    names = [str(s).strip() for s in arr]
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise BadInput(f"{path}: column '{n}': the name appears twice in 'names'; give each column its own")
        seen.add(n)
    return names


def _mat_time(path: Path, v: object, name: str = "time") -> np.ndarray:
    problem = _mat_problem(v)
    if problem is None and np.asarray(v).ndim > 1:
        problem = f"a {'x'.join(map(str, np.shape(v)))} matrix; time is one vector"
    if problem is not None:
        raise BadInput(f"{path}: column '{name}': {problem}")
    return np.atleast_1d(np.asarray(v)).astype(float)


def _mat_vector(path: Path, name: str, v: object) -> np.ndarray:
    problem = _mat_problem(v)
    if problem is None and np.asarray(v).ndim > 1:
        problem = f"a {'x'.join(map(str, np.shape(v)))} matrix; a column is one vector"
    if problem is not None:
        raise BadInput(f"{path}: column '{name}': {problem}")
    v = np.atleast_1d(np.asarray(v))
    if v.dtype.kind == "b":
        return v.astype(bool)
    if v.dtype.kind in "iu":
        return v.astype(np.uint64 if v.dtype.kind == "u" and v.dtype.itemsize == 8 else np.int64)
    return v.astype(float)


register_reader(".mat", read_mat)
