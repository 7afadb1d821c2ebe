"""Result files: the case CSVs and metrics.json, and the output folder's check, all written through
the one atomic writer (`pvi_cosim.core.atomic`: temporary name, fsync, rename; symlinks replaced,
never followed; devices and folders refused). The writer itself sits in core so that every layer
that writes a file (figures in analysis, a design study's JSON) uses the same one."""

from __future__ import annotations

import json
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core.atomic import atomic_write, check_target, copy_file, save_figure, write_bytes, write_text
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.results import RunResult

__all__ = ["atomic_write", "check_output_dir", "check_target", "copy_file", "read_csv", "save_figure",
           "write_bytes", "write_csv", "write_json", "write_text"]


def check_output_dir(out_dir: Path, files: Iterable[str] = ()) -> None:
    """Create `out_dir` and prove it writable before any case runs (not after minutes of work);
    refuse result names there that are not regular files (a FIFO, a device, a folder)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as exc:
        raise BadInput(f"--out {out_dir}: cannot write results there ({exc.strerror or exc})") from None
    for name in files:
        check_target(out_dir / name)


def write_csv(path: Path, result: RunResult) -> Path:
    """Write time + columns atomically (a reader never sees a half-written file).

    Float columns are written with 17 significant digits (they read back to the same bits);
    integer and Boolean columns keep their type (integers as integers, Booleans as 0/1)."""
    names = ["time", *result.columns]
    columns = [result.time, *result.columns.values()]
    if all(np.asarray(c).dtype.kind == "f" for c in columns):
        data = np.column_stack(columns) if len(result.time) else np.zeros((0, len(names)))
        return atomic_write(path, lambda fh: np.savetxt(fh, data, delimiter=",", header=",".join(names),
                                                        comments="", fmt="%.17g"))
    row_fmt = ",".join("%.17g" if np.asarray(c).dtype.kind == "f" else "%d" for c in columns) + "\n"
    lists = [np.asarray(c).tolist() for c in columns]  # Python ints: exact for int64 and uint64

    def write(fh: Any) -> None:
        fh.write(",".join(names) + "\n")
        for row in zip(*lists, strict=True):
            fh.write(row_fmt % row)

    return atomic_write(path, write)


def write_json(path: Path, doc: dict[str, Any]) -> Path:
    return write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a case CSV written by `write_csv` back into {column name: values}."""
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
