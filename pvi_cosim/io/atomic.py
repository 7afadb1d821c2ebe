"""Result files: the case CSVs and metrics.json, and the output folder's check, all written through
the one atomic writer (`pvi_cosim.core.atomic`: temporary name, fsync, rename; symlinks replaced,
never followed; devices and folders refused). The writer itself sits in core so that every layer
that writes a file (figures in analysis, a design study's JSON) uses the same one."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np

from pvi_cosim.core.atomic import atomic_write, check_target, copy_file, save_figure, write_bytes, write_text
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.results import RunResult

__all__ = ["OutputLock", "refuse_inputs",
           "atomic_write", "check_output_dir", "check_target", "copy_file", "csv_header", "csv_writer", "read_csv",
           "save_figure", "write_bytes", "write_csv", "write_json", "write_text"]


def refuse_inputs(outputs: Iterable[Path], inputs: Iterable[Path | str | None], what: str = "output") -> None:
    """BadInput when an output would overwrite one of the run's inputs (an FMU, a table, the
    scenario): compared by the file they are (links and `..` resolved), not by spelling."""
    real = {}
    for i in inputs:
        if i is not None and os.path.exists(i):
            real[os.path.realpath(i)] = i
    for out in outputs:
        hit = real.get(os.path.realpath(out))
        if hit is not None:
            raise BadInput(f"{out}: is the input {hit}; writing the {what} there would destroy it; "
                           "give another output path")


class OutputLock:
    """An exclusive lock on an output folder (`flock` on the folder itself, so no lock file is left
    behind), held while a run writes there: a second run into the same folder is refused instead of
    interleaving its metrics.json with the first's."""

    def __init__(self, out_dir: Path) -> None:
        try:
            self._fd = os.open(out_dir, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        except OSError as exc:
            raise BadInput(f"--out {out_dir}: cannot lock it for this run ({exc.strerror or exc})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(self._fd)
            raise BadInput(f"--out {out_dir}: another pvi-cosim run is writing there; wait for it to end "
                           "or give another --out") from None

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = -1

    def __enter__(self) -> OutputLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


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


#: First characters that make a spreadsheet read a cell as a formula (OWASP's CSV injection list).
_FORMULA = ("=", "+", "-", "@", "\t", "\r")


def csv_field(name: str) -> str:
    """One header field, per RFC 4180: quoted (inner quotes doubled) when it holds a comma, a quote,
    CR or LF. A name a spreadsheet would run as a formula (first character = + - @ TAB CR) gets a
    leading apostrophe and quotes, which every spreadsheet shows as text; `read_csv` strips it."""
    if name.startswith((*_FORMULA, "'")):  # a name's own leading apostrophe is kept the same way
        name = "'" + name
    elif not any(c in name for c in ',"\r\n'):
        return name
    return '"' + name.replace('"', '""') + '"'


def csv_header(names: Iterable[str]) -> str:
    return ",".join(csv_field(n) for n in names)


def csv_writer(result: RunResult) -> Callable[[IO[Any]], None]:
    """`write(fh)` putting time + columns on `fh` as `write_csv` documents."""
    names = ["time", *result.columns]
    header = csv_header(names)
    columns = [result.time, *result.columns.values()]
    if all(np.asarray(c).dtype.kind == "f" for c in columns):
        data = np.column_stack(columns) if len(result.time) else np.zeros((0, len(names)))
        return lambda fh: np.savetxt(fh, data, delimiter=",", header=header, comments="", fmt="%.17g")
    row_fmt = ",".join("%.17g" if np.asarray(c).dtype.kind == "f" else "%d" for c in columns) + "\n"
    lists = [np.asarray(c).tolist() for c in columns]  # Python ints: exact for int64 and uint64

    def write(fh: Any) -> None:
        fh.write(header + "\n")
        for row in zip(*lists, strict=True):
            fh.write(row_fmt % row)

    return write


def write_csv(path: Path, result: RunResult) -> Path:
    """Write time + columns atomically (a reader never sees a half-written file).

    Float columns are written with 17 significant digits (they read back to the same bits);
    integer and Boolean columns keep their type (integers as integers, Booleans as 0/1). Header
    names are quoted as `csv_field` says."""
    return atomic_write(path, csv_writer(result))


def write_json(path: Path, doc: dict[str, Any]) -> Path:
    return write_text(path, json.dumps(doc, indent=2, allow_nan=False) + "\n")


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Read a case CSV written by `write_csv` back into {column name: values}."""
    with open(path, newline="") as fh:
        names = [n[1:] if n.startswith("'") else n for n in next(csv.reader(fh))]
        data = np.loadtxt(fh, delimiter=",", ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}
