"""The one way pvi-cosim writes a file: CSV, JSON, PNG, HTML, Markdown, parquet, SSP and FMU.

`atomic_write(path, write)` hands `write` an open file object on a fresh temporary file in the
target's folder (created with O_EXCL, so never a file someone placed there), fsyncs it and renames
it over `path`. So:

- a reader, a crash, a full disk or a signal never leaves a half-written file under the final name,
  and nothing named `.partial` survives a failure;
- an existing `path` that is not a regular file is never replaced: a character device (/dev/null,
  a terminal) is written through, in place; a symlink, a FIFO, a socket, a block device or a folder
  is refused before anything is written (a symlink is neither replaced, which would destroy a link
  someone made, e.g. /dev/stdout as root, nor followed, which would write wherever it points);
- the write runs in an `interrupts.region("defer")`: a Ctrl-C or SIGTERM in the middle of it is
  held until the file is complete.

Errors: a path that cannot be written (read-only folder, a parent that is a file, a device) is a
`BadInput` (exit 2); a write that fails part-way (disk full, file size limit) an `OutputError`
(exit 1). Both name the path in one line.
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from pvi_cosim.core import interrupts
from pvi_cosim.core.errors import BadInput, OutputError

#: errno values that mean "the data did not fit", not "this path is wrong".
_FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO}


def _read_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()  # read once: os.umask can only be read by setting it, which races with threads

_KINDS = {stat.S_IFLNK: "a symbolic link", stat.S_IFBLK: "a block device", stat.S_IFIFO: "a FIFO",
          stat.S_IFSOCK: "a socket", stat.S_IFDIR: "a folder"}


def check_target(path: Path) -> bool:
    """BadInput unless `path` is absent, a regular file or a character device; True for a device
    (which the write goes through instead of replacing)."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise BadInput(f"{path}: cannot write there ({exc.strerror or exc})") from None
    if stat.S_ISCHR(st.st_mode):
        return True
    if not stat.S_ISREG(st.st_mode):
        kind = _KINDS.get(stat.S_IFMT(st.st_mode), "not a regular file")
        hint = " (for standard output give -o -)" if stat.S_ISLNK(st.st_mode) else ""
        raise BadInput(f"{path}: exists and is {kind}; give the path of a file to write{hint}")
    return False


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def atomic_write(path: Path | str, write: Callable[[IO[Any]], object], *, binary: bool = False) -> Path:
    """Write `path` through `write(fh)` atomically (see the module doc); returns `path`."""
    path = Path(path)
    if check_target(path):
        return _write_device(path, write, binary)
    with interrupts.region("defer"):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
        except OSError as exc:
            raise BadInput(f"{path}: cannot write there ({_reason(exc)})") from None
        try:
            os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; results are ordinary files
            with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
                write(fh)
                interrupts.checkpoint("write")
                fh.flush()
                _fault_hook(fh)
                os.fsync(fh.fileno())
            check_target(path)  # a folder put there while we wrote would take the file inside it
            os.replace(tmp, path)
        except BaseException as exc:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            if isinstance(exc, OSError):
                cls = OutputError if exc.errno in _FULL else BadInput
                raise cls(f"{path}: cannot write results ({_reason(exc)})") from None
            raise
    return path


def _write_device(path: Path, write: Callable[[IO[Any]], object], binary: bool) -> Path:
    """Write through to the character device `path` (opened without following a link planted since
    the check, and checked again once open)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_NOFOLLOW | os.O_NOCTTY)
    except OSError as exc:
        raise BadInput(f"{path}: cannot write there ({_reason(exc)})") from None
    with interrupts.region("defer"):
        try:
            if not stat.S_ISCHR(os.fstat(fd).st_mode):
                os.close(fd)
                raise BadInput(f"{path}: changed while it was opened; give the path of a file to write")
            with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
                write(fh)
                fh.flush()
        except OSError as exc:
            cls = OutputError if exc.errno in _FULL else BadInput
            raise cls(f"{path}: cannot write results ({_reason(exc)})") from None
    return path


def write_text(path: Path | str, text: str) -> Path:
    return atomic_write(path, lambda fh: fh.write(text))


def write_bytes(path: Path | str, data: bytes) -> Path:
    return atomic_write(path, lambda fh: fh.write(data), binary=True)


def copy_file(src: Path, path: Path | str) -> Path:
    """Copy the file `src` to `path` atomically (a staged FMU or archive to its final place)."""

    def copy(fh: IO[bytes]) -> None:
        with open(src, "rb") as s:
            shutil.copyfileobj(s, fh, 1 << 20)

    return atomic_write(path, copy, binary=True)


def _no_fault(fh: IO[Any]) -> None:
    pass


#: Test hook: called after the data is written and flushed, before fsync and rename (a test makes
#: it raise OSError(ENOSPC) to simulate a full disk).
_fault_hook: Callable[[IO[Any]], None] = _no_fault


def save_figure(fig: Any, path: Path | str, dpi: int = 110) -> Path:
    """A matplotlib figure as a PNG (or the format of `path`'s suffix), written atomically."""
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi), binary=True)
