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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
    """Advance `below` over the samples within math.isclose of t (fmpy's test for "reached")."""
    j = below.copy()
    n = len(time)
    while True:
        nxt = np.minimum(j + 1, n - 1)
        close = (j + 1 < n) & (np.abs(time[nxt] - t) <= 1e-9 * np.maximum(np.abs(time[nxt]), np.abs(t)))
        if not close.any():
            return j
        j[close] += 1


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
    if columns is not None:
        missing = [c for c in columns if c not in table.columns]
        if missing:
            have = table.available if table.available is not None else list(table.columns)
            raise BadInput(f"{path}: column '{missing[0]}' not found (columns: {', '.join(have)})")
        table.columns = {c: table.columns[c] for c in columns}
    _check(table)
    return table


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


def read_csv(path: Path, columns: Sequence[str] | None = None) -> Table:
    """A comma-separated file: a header row (`name` or `name [unit]`), then numbers; the first
    column is time. Lines starting with `#` and blank lines are skipped. Integers stay integers,
    `true`/`false` are booleans."""
    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise BadInput(f"{path}: {size} bytes, more than a table may be ({MAX_CSV_BYTES})")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise BadInput(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise BadInput(f"{path}: empty table (a header row and at least one data row are needed)")
    reader = csv.reader([line for _, line in lines])
    try:
        header_row, *data = list(reader)
    except csv.Error:  # never quote the file: its content is not ours to echo
        row = lines[min(max(reader.line_num, 1), len(lines)) - 1][0]
        raise BadInput(f"{path}: row {row}: not a CSV row (a field longer than {MAX_CSV_FIELD} characters, "
                       "or a stray quote)") from None
    numbers = [n for n, _ in lines]
    names, units = [], {}
    for cell in header_row:
        m = _HEADER_UNIT.match(cell.strip())
        name, unit = (m.group(1), m.group(2).strip() or None) if m else (cell.strip(), None)
        if not name or name in units:
            raise BadInput(f"{path}: row {numbers[0]}: column name '{name}' is empty or repeated")
        names.append(name)
        units[name] = unit
    if len(names) < 2:
        raise BadInput(f"{path}: row {numbers[0]}: a time column and at least one signal column are needed")
    wanted = set(columns) if columns is not None else set(names[1:])
    cells: list[list[str]] = [[] for _ in names]
    for row_no, row in zip(numbers[1:], data, strict=True):
        if len(row) != len(names):
            raise BadInput(f"{path}: row {row_no}: {len(row)} values, the header has {len(names)}")
        for k, cell in enumerate(row):
            cells[k].append(cell.strip())
    rows = np.array(numbers[1:], dtype=np.int64)
    time = _column(path, names[0], cells[0], rows).astype(float)
    cols = {n: _column(path, n, cells[k], rows) for k, n in enumerate(names) if k and n in wanted}
    return Table(path, time, cols, {n: units[n] for n in cols}, rows, names[1:])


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

def read_mat(path: Path, columns: Sequence[str] | None = None) -> Table:
    """A MATLAB file with a `time` vector and equally long vectors (each a column, in file order),
    or one matrix whose first column is time, named by a `names` string array if present."""
    from scipy.io import loadmat

    size = path.stat().st_size
    if size > MAX_CSV_BYTES:
        raise BadInput(f"{path}: {size} bytes, more than a table may be ({MAX_CSV_BYTES})")

    try:
        data = loadmat(str(path), squeeze_me=True)
    except Exception as exc:  # scipy raises ValueError, TypeError, ... on a file that is not MAT
        raise BadInput(f"{path}: not a readable MAT file ({exc})") from None
    data = {k: v for k, v in data.items() if not k.startswith("__")}
    if "time" in data:
        time = np.atleast_1d(np.asarray(data.pop("time"), dtype=float))
        cols = {k: _mat_vector(path, k, v) for k, v in data.items() if isinstance(v, np.ndarray) and v.ndim <= 1
                and v.dtype.kind in "biuf"}
    else:
        names = [str(s).strip() for s in np.atleast_1d(data.pop("names"))] if "names" in data else None
        mats = [(k, v) for k, v in data.items() if isinstance(v, np.ndarray) and v.ndim == 2 and v.dtype.kind in "biuf"]
        if len(mats) != 1:
            raise BadInput(f"{path}: expected a 'time' vector or exactly one matrix (time in its first column)")
        key, mat = mats[0]
        if names is None:
            names = ["time", *(f"{key}_{j}" for j in range(1, mat.shape[1]))]
        if len(names) != mat.shape[1]:
            raise BadInput(f"{path}: 'names' has {len(names)} entries, '{key}' has {mat.shape[1]} columns")
        time = mat[:, 0].astype(float)
        cols = {n: _mat_vector(path, n, mat[:, j]) for j, n in enumerate(names) if j}
    available = list(cols)
    if columns is not None:
        cols = {k: v for k, v in cols.items() if k in set(columns)}
    return Table(path, time, cols, dict.fromkeys(cols), available=available)


def _mat_vector(path: Path, name: str, v: np.ndarray) -> np.ndarray:
    v = np.atleast_1d(v)
    if v.dtype.kind == "b":
        return v.astype(bool)
    if v.dtype.kind in "iu":
        return v.astype(np.uint64 if v.dtype.kind == "u" and v.dtype.itemsize == 8 else np.int64)
    return v.astype(float)


register_reader(".mat", read_mat)
