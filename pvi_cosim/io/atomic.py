"""Writing results so that nothing is lost: every file goes through a temporary name in the same
folder, is fsynced and renamed, so a file under its final name is always complete."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core.errors import BadInput, OutputError
from pvi_cosim.core.results import RunResult


def check_output_dir(out_dir: Path) -> None:
    """Create `out_dir` and prove it writable before any case runs (not after minutes of work)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out_dir):
            pass
    except OSError as exc:
        raise BadInput(f"--out {out_dir}: cannot write results there ({exc.strerror or exc})") from None


def _read_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()  # read once: os.umask can only be read by setting it, which races with threads


def atomic_write(path: Path, write: Callable[[Any], None], *, binary: bool = False) -> Path:
    """Write through a unique temporary file in the same folder, fsync it, then rename it over
    `path`: a reader (or a crash, Ctrl-C or power loss) never sees a half-written file under the
    final name, and two runs writing the same folder do not share a temporary file. `write` gets a
    text file handle, or with `binary` a binary one (the MAT, MF4 and Parquet writers)."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write results ({exc.strerror or exc})") from None
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; results are ordinary files
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"{path}: cannot write results ({exc.strerror or exc})") from None
        raise
    return path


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
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    return atomic_write(path, lambda fh: fh.write(text))


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a case CSV written by `write_csv` back into {column name: values}."""
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
