"""run.json: what a result folder holds and how it was made.

Every command that writes results (`run`, `simulate`, `report`, `sweep`) keeps a record beside them:
the command line, the resolved scenario as run and its overrides, the versions of Python and of the
libraries the numbers depend on, each FMU's path and sha256, start and end times, and the status of
every case with the files it wrote. The record is rewritten (atomically) as each case ends, so an
interrupted or killed run leaves one that says how far it got ("status": "running" if killed).

A result folder holds one run's results only. Before a run writes into a folder that holds an earlier
run's results, `retire_previous` moves them into `previous/` (an older `previous/` is replaced): a
rerun of some cases never leaves the other cases' old files beside the new ones.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import math
import os
import platform
import shutil
import sys
from collections.abc import Iterable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from pvi_cosim.core.atomic import write_text
from pvi_cosim.core.errors import OutputError

NAME = "run.json"
PREVIOUS = "previous"
FORMAT = 1  # the record's layout; raised when a key changes meaning

#: Distributions whose versions a result depends on (missing ones are recorded as null).
PACKAGES = ("pvi-cosim", "fmpy", "pythonfmu", "numpy", "scipy", "matplotlib", "pydantic", "PyYAML", "tqdm",
            "dask", "distributed", "asammdf", "pyarrow")


_COMMAND_LINE: list[str] | None = None


def set_command_line(argv: list[str]) -> None:
    """The command line a record names (`pvi-cosim` and its arguments, as `app.cli.main` got them); without
    it the process's own sys.argv."""
    global _COMMAND_LINE
    _COMMAND_LINE = list(argv)


def command_line() -> list[str]:
    return list(_COMMAND_LINE) if _COMMAND_LINE is not None else [Path(sys.argv[0]).name, *sys.argv[1:]]


def now() -> str:
    """The current UTC time, ISO 8601 with milliseconds."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def versions() -> dict[str, str | None]:
    """Python and the installed versions of `PACKAGES` (None where one is not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def source() -> dict[str, Any] | None:
    """The git commit of the checkout pvi_cosim runs from (and whether tracked files differ from it);
    None for an installed wheel or without git."""
    import subprocess

    top = Path(__file__).resolve().parents[2]
    if not (top / ".git").exists():
        return None
    try:
        def git(*args: str) -> str:
            return subprocess.run(["git", "-C", str(top), *args], capture_output=True, text=True, timeout=10,
                                  check=True).stdout.strip()

        return {"checkout": str(top), "commit": git("rev-parse", "HEAD"),
                "modified": bool(git("status", "--porcelain", "--untracked-files=no"))}
    except (OSError, subprocess.SubprocessError):
        return None


def sha256(path: Path) -> str | None:
    """The file's sha256 (an unpacked FMU folder: of its files' relative names and contents, in order)."""
    digest = hashlib.sha256()
    try:
        if path.is_dir():
            for sub in sorted(p for p in path.rglob("*") if p.is_file()):
                digest.update(str(sub.relative_to(path)).encode() + b"\0")
                _feed(digest, sub)
        else:
            _feed(digest, path)
    except OSError:
        return None
    return digest.hexdigest()


def _feed(digest: Any, path: Path) -> None:
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)


def fmu_entries(paths: Iterable[Path]) -> dict[str, dict[str, str | None]]:
    """{resolved path: {"sha256": ...}} of each FMU file once."""
    out: dict[str, dict[str, str | None]] = {}
    for p in paths:
        key = str(Path(p).resolve())
        if key not in out:
            out[key] = {"sha256": sha256(Path(p))}
    return out


def json_safe(value: Any) -> Any:
    """`value` with paths as strings and non-finite floats as strings ("inf"), for json.dumps(allow_nan=False)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set)):
        return [json_safe(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "item") and callable(value.item) and getattr(value, "shape", None) == ():
        value = value.item()  # a numpy scalar
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


class RunRecord:
    """run.json of one command's result folder (or `path` for a single result file's record)."""

    def __init__(self, command: str, out_dir: Path, *, path: Path | None = None, **fields: Any) -> None:
        self.path = Path(path) if path is not None else Path(out_dir) / NAME
        self.doc: dict[str, Any] = {
            "format": FORMAT, "command": command, "argv": command_line(),
            "cwd": os.getcwd(), "status": "running", "started": now(), "ended": None,
            "versions": versions(), "source": source(),
            "platform": {"system": platform.system(), "machine": platform.machine(),
                         "python_implementation": platform.python_implementation()},
            **json_safe(fields), "cases": {}, "files": [],
        }

    def set(self, **fields: Any) -> None:
        self.doc.update(json_safe(fields))

    def case(self, name: str, **fields: Any) -> None:
        """Record (or update) case `name`: its status, times, files..."""
        self.doc["cases"].setdefault(name, {}).update(json_safe(fields))

    def add_files(self, names: Iterable[str | Path]) -> None:
        for n in names:
            rel = _relative(Path(n), self.path.parent)
            if rel not in self.doc["files"]:
                self.doc["files"].append(rel)

    def write(self) -> Path:
        import json

        try:
            return write_text(self.path, json.dumps(self.doc, indent=2, allow_nan=False) + "\n")
        except ValueError as exc:  # a value json cannot hold: a bug here, not the user's input
            raise OutputError(f"{self.path}: cannot write the run record ({exc})") from None

    def finish(self, status: str) -> Path:
        self.doc["status"] = status
        self.doc["ended"] = now()
        return self.write()


def _relative(path: Path, folder: Path) -> str:
    try:
        return str(path.resolve().relative_to(folder.resolve()))
    except ValueError:
        return str(path)


def previous_files(out_dir: Path, known: Iterable[str]) -> list[Path]:
    """The earlier run's result files in `out_dir`: those its run.json lists, else the names `known`
    (the files this command writes there), plus run.json itself; only regular files that exist."""
    import json

    names = set(known)
    record = out_dir / NAME
    if record.is_file():
        try:
            doc = json.loads(record.read_text())
            names |= {str(f) for f in doc.get("files", []) if isinstance(f, str)}
        except (OSError, ValueError, AttributeError):
            pass  # an unreadable record: the known names still go
        names.add(NAME)
    out = []
    for name in sorted(names):
        p = out_dir / name
        if Path(name).is_absolute() or ".." in Path(name).parts or Path(name).parts[:1] == (PREVIOUS,):
            continue  # a record naming files outside the folder (or previous/ itself) is not followed
        if p.is_file() and not p.is_symlink():
            out.append(p)
    return out


def retire_previous(out_dir: Path, known: Iterable[str]) -> Path | None:
    """Move an earlier run's results (`previous_files`) from `out_dir` into `out_dir/previous/`,
    replacing an older previous/; returns previous/ if anything moved, else None."""
    files = previous_files(out_dir, known)
    if not files:
        return None
    target = out_dir / PREVIOUS
    staging = out_dir / f".{PREVIOUS}.new"
    try:
        if staging.exists():
            shutil.rmtree(staging)
        for f in files:
            dest = staging / f.relative_to(out_dir)
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(f, dest)
        if target.is_symlink() or target.is_file():
            target.unlink()
        elif target.exists():
            shutil.rmtree(target)
        os.replace(staging, target)
    except OSError as exc:
        raise OutputError(f"--out {out_dir}: cannot move the earlier results into {PREVIOUS}/ "
                          f"({exc.strerror or exc})") from None
    return target
