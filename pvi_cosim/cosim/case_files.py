"""Where a running case's rows and its finished result go while the FMUs are still loaded.

An FMU that crashes (a segfault in doStep, an abort in fmi2Terminate, `exit()` anywhere) takes the
process with it, and so would take every row computed in memory. Two hooks, set by the caller of
the master for one case (`app.runner`, `simulate`) and read by the master and its recorder:

- `rows`: the recorder keeps its record in a memory-mapped `.npy` file there instead of in memory
  (`Recorder`), with a `.json` beside it naming the columns. A row is in the page cache, so in the
  file, as soon as the kernel or the loop has copied it: after a `kill -9` or a crash, `np.load`
  reads every row computed (rows not reached are NaN). The caller removes both files once the
  case's own files are written.
- `deliver`: the master hands the result to this callback after the last step and before it
  terminates and frees the FMUs, so the case's CSV and metrics are on disk before the FMU's
  fmi2Terminate / fmi2FreeInstance run (a crash or a hang there loses nothing).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from pathlib import Path
from typing import Any

from pvi_cosim.core.results import RunResult

_ROWS: ContextVar[Path | None] = ContextVar("pvi_rows_file", default=None)
_DELIVER: ContextVar[Callable[[RunResult], None] | None] = ContextVar("pvi_deliver", default=None)


@contextlib.contextmanager
def case_files(rows: Path | None = None, deliver: Callable[[RunResult], None] | None = None) -> Iterator[None]:
    """Within: the recorder streams its rows to `rows` (.npy) and the master calls `deliver(result)`
    before freeing the FMUs."""
    tokens = _ROWS.set(rows), _DELIVER.set(deliver)
    try:
        yield
    finally:
        _ROWS.reset(tokens[0])
        _DELIVER.reset(tokens[1])


def rows_file() -> Path | None:
    return _ROWS.get()


def deliver(result: RunResult) -> bool:
    """Hand `result` to the caller's callback (once per case); False when there is none."""
    fn = _DELIVER.get()
    if fn is None:
        return False
    _DELIVER.set(None)
    fn(result)
    return True


def describe_rows(path: Path, columns: dict[str, int], start: float, dt: float) -> None:
    """The `.json` beside a rows file: which column of the record holds which variable; row j is at
    t = start + j * dt."""
    doc: dict[str, Any] = {"rows": path.name, "time": {"start": start, "step": dt}, "columns": columns}
    path.with_suffix(".json").write_text(json.dumps(doc, indent=1) + "\n")


def remove_rows(path: Path) -> None:
    for p in (path, path.with_suffix(".json")):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(p)
