"""A sweep's stored points (`points/<key>.json`) and its table (`sweep.parquet`, `sweep.csv`), streamed.

The client keeps no point's result in memory once it is stored: the table is written from the store
in batches of `BATCH` rows (one pass to learn the columns and their types, one to write), so the
parent's memory does not grow with the number of points beyond the points' keys and statuses.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.analysis.metrics import metrics
from pvi_cosim.app.sweepfile import Point, Sweep
from pvi_cosim.io.atomic import atomic_write, write_text

#: Table columns for metrics, in this order first (others follow sorted).
METRIC_ORDER = (*(m.key for m in metrics()), "tail_saturation", "tail_rms", "limit_cycle")
TAIL = ("status", "reason", "retries", "wall_time_s", "sim_wall_time_s")
#: Rows per Parquet row group and CSV chunk.
BATCH = 2000


class PointStore:
    """One JSON file per finished point under `folder`, written atomically."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def timeout_path(self, key: str) -> Path:
        """Where a worker's step watchdog leaves a hanging point's outcome (see `run_point`)."""
        return self.folder / f"{key}.timeout"

    def get(self, key: str) -> dict[str, Any] | None:
        path = self.path(key)
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError):
            return None  # missing or unreadable: the point simply runs again
        return doc if isinstance(doc, dict) and doc.get("key") == key else None

    def statuses(self, keys: set[str]) -> dict[str, str]:
        """The stored status of each of `keys` that has a stored result."""
        out = {}
        for key in keys:
            doc = self.get(key)
            if doc is not None:
                out[key] = str(doc.get("status"))
        return out

    def write(self, doc: dict[str, Any]) -> Path:
        self.folder.mkdir(parents=True, exist_ok=True)
        path = write_text(self.path(doc["key"]), json.dumps(doc, indent=1, allow_nan=False, default=_plain) + "\n")
        self.timeout_path(doc["key"]).unlink(missing_ok=True)
        return path


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON")


def finite(value: Any) -> Any:
    """`value` with every non-finite float (recursively in dicts) as None: JSON has no NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    return value


def table_row(sweep: Sweep, p: Point, rec: dict[str, Any] | None) -> dict[str, Any]:
    """One table row: index, key, the point's values, its metrics, status, reason, retries, wall time."""
    row: dict[str, Any] = {"index": p.index, "key": p.key}
    row.update(p.values)
    if rec is None:
        row.update(status="pending", reason=None, retries=None, wall_time_s=None, sim_wall_time_s=None)
        return row
    for name, value in (rec.get("metrics") or {}).items():
        row[name] = value
    row.update(status=rec.get("status"), reason=rec.get("reason"), retries=rec.get("retries", 0),
               wall_time_s=rec.get("wall_time_s"), sim_wall_time_s=rec.get("sim_wall_time_s"))
    return row


def _rows(sweep: Sweep, points: list[Point], store: PointStore) -> Iterator[dict[str, Any]]:
    for p in points:
        yield table_row(sweep, p, store.get(p.key))


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    return "string"


def _arrow_type(kinds: set[str]) -> Any:
    import pyarrow as pa

    if not kinds or kinds <= {"float", "int"} and "float" in kinds:
        return pa.float64()
    if kinds == {"bool"}:
        return pa.bool_()
    if kinds == {"int"}:
        return pa.int64()
    return pa.string()


def _cast(value: Any, kind: Any) -> Any:
    import pyarrow as pa

    if value is None:
        return None
    if kind == pa.float64():
        return float(value)
    if kind == pa.string():
        return str(value)
    return value


def table_schema(sweep: Sweep, points: list[Point], store: PointStore) -> Any:
    """The table's columns (index, key, the varied keys, metrics, the tail) and their Arrow types."""
    import pyarrow as pa

    kinds: dict[str, set[str]] = {}
    for row in _rows(sweep, points, store):
        for name, value in row.items():
            kinds.setdefault(name, set())
            if value is not None:
                kinds[name].add(_kind(value))
    head = ["index", "key", *sweep.keys]
    seen = set(kinds) - set(head) - set(TAIL)
    names = head + [m for m in METRIC_ORDER if m in seen] + sorted(seen - set(METRIC_ORDER)) + list(TAIL)
    return pa.schema([(n, _arrow_type(kinds.get(n, set()))) for n in names])


def write_table(sweep: Sweep, points: list[Point], store: PointStore, out_dir: Path) -> list[Path]:
    """`sweep.parquet` and `sweep.csv` in `out_dir` from the stored points, written atomically in
    batches of BATCH rows; returns their paths."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    schema = table_schema(sweep, points, store)

    def batches() -> Iterator[Any]:
        chunk: list[dict[str, Any]] = []
        for row in _rows(sweep, points, store):
            chunk.append(row)
            if len(chunk) == BATCH:
                yield _batch(chunk, schema)
                chunk = []
        if chunk or not points:
            yield _batch(chunk, schema)

    def parquet(fh: Any) -> None:
        with pq.ParquetWriter(fh, schema) as writer:
            for b in batches():
                writer.write_batch(b)

    def csv(fh: Any) -> None:
        with pacsv.CSVWriter(fh, schema) as writer:
            for b in batches():
                writer.write_batch(b)

    return [atomic_write(out_dir / "sweep.parquet", parquet, binary=True),
            atomic_write(out_dir / "sweep.csv", csv, binary=True)]


def _batch(rows: list[dict[str, Any]], schema: Any) -> Any:
    import pyarrow as pa

    arrays = [pa.array([_cast(r.get(f.name), f.type) for r in rows], type=f.type) for f in schema]
    return pa.RecordBatch.from_arrays(arrays, schema=schema)


def read_table(path: Path, columns: list[str] | None = None) -> list[dict[str, Any]]:
    """The rows of a `sweep.parquet` written by `write_table` (only `columns`, if given)."""
    import pyarrow.parquet as pq

    return pq.read_table(path, columns=columns).to_pylist()

