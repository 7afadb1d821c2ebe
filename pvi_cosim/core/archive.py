"""Every zip archive pvi-cosim opens (an FMU, an SSP, a container FMU) goes through here.

A zip's directory says how large each member is and the member data may lie about it, so the
limits are applied twice: from the directory before anything is written (member count, declared
total, member names, a member's declared size against the XML cap), and again while
decompressing, counting the bytes that really come out. A refusal is a `BadInput` (exit 2) naming
the archive and the member, and a refused extraction leaves nothing behind.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import zipfile
from collections.abc import Iterator
from pathlib import Path, PurePosixPath

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import MAX_ARCHIVE_MEMBERS, MAX_UNPACKED_BYTES, MAX_XML_BYTES

_CHUNK = 1 << 20


def _member_problem(name: str) -> str | None:
    """Why a member name may not be extracted, or None. zipfile would silently rewrite an absolute
    or `..` name to something else; an FMU built that way is broken, so it is refused instead."""
    if "\\" in name or "\0" in name:
        return "has a backslash or NUL in its name"
    p = PurePosixPath(name)
    if p.is_absolute() or (p.parts and ":" in p.parts[0]):
        return "has an absolute path"
    if ".." in p.parts:
        return "has a '..' path component"
    return None


@contextlib.contextmanager
def open_archive(path: Path, what: str = "archive") -> Iterator[zipfile.ZipFile]:
    """Open `path` as a zip and check its directory: member count, declared total size, member names."""
    label = {"FMU": "an FMU", "SSP": "an SSP", "archive": "a zip"}.get(what, f"a {what}")
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        raise BadInput(f"{path}: not {label} archive (a zip file): {exc}") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_ARCHIVE_MEMBERS:
            raise BadInput(f"{path}: {len(infos)} members, more than the {MAX_ARCHIVE_MEMBERS} {label} archive "
                           "may hold")
        total = sum(i.file_size for i in infos)
        if total > MAX_UNPACKED_BYTES:
            raise BadInput(f"{path}: unpacks to {total} bytes, more than the {MAX_UNPACKED_BYTES} {label} archive "
                           "may (docs/reliability.md)")
        seen: set[str] = set()
        for info in infos:
            problem = _member_problem(info.filename)
            if problem:
                raise BadInput(f"{path}: member {info.filename!r} {problem}; refused")
            if info.filename in seen:  # which copy a reader takes differs between tools: refuse both
                raise BadInput(f"{path}: member {info.filename!r} appears twice in the archive; refused")
            seen.add(info.filename)
        yield zf


def _copy(zf: zipfile.ZipFile, info: zipfile.ZipInfo, out: io.RawIOBase | io.BufferedIOBase | None,
          budget: int, where: str) -> int:
    """Decompress one member into `out` (or nowhere), at most its declared size and `budget` bytes;
    the CRC is checked by zipfile at the member's end. Returns the bytes read."""
    limit = min(info.file_size, budget)
    n = 0
    try:
        with zf.open(info) as src:
            while chunk := src.read(_CHUNK):
                n += len(chunk)
                if n > limit:
                    raise BadInput(f"{where}: member {info.filename!r} unpacks to more than its declared "
                                   f"{info.file_size} bytes or the {MAX_UNPACKED_BYTES}-byte cap; refused")
                if out is not None:
                    out.write(chunk)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError, ValueError) as exc:
        raise BadInput(f"{where}: member {info.filename!r} is damaged ({exc})") from None
    except RuntimeError as exc:  # an encrypted member
        raise BadInput(f"{where}: member {info.filename!r} cannot be read ({exc})") from None
    return n


def read_member(zf: zipfile.ZipFile, name: str, where: str, cap: int | None = None) -> bytes:
    """The bytes of member `name`, refused when its declared or real size is above `cap` (default
    MAX_XML_BYTES: the members we read into memory are XML)."""
    cap = MAX_XML_BYTES if cap is None else cap
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise BadInput(f"{where}: no {name} in the archive") from None
    if info.file_size > cap:
        raise BadInput(f"{where}: {name} is {info.file_size} bytes, more than the {cap} it may be")
    buf = io.BytesIO()
    _copy(zf, info, buf, cap, where)
    return buf.getvalue()


def verify(zf: zipfile.ZipFile, where: str) -> None:
    """Decompress every member without writing it: CRC and real sizes checked (refused at load time,
    not half-way into an extraction)."""
    budget = MAX_UNPACKED_BYTES
    for info in zf.infolist():
        budget -= _copy(zf, info, None, budget, where)


def extract(path: Path, dest: Path, what: str = "archive") -> None:
    """Unpack `path` into the folder `dest` under the limits; on any refusal `dest` is emptied."""
    where = str(path)
    try:
        with open_archive(path, what) as zf:
            budget = MAX_UNPACKED_BYTES
            for info in zf.infolist():
                target = dest.joinpath(*PurePosixPath(info.filename).parts)
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with open(target, "xb") as out:
                    budget -= _copy(zf, info, out, budget, where)
                mode = (info.external_attr >> 16) & 0o777
                if mode & 0o111:
                    target.chmod(0o755)  # FMU binaries; fmpy's extractall drops the bits too
    except BaseException:
        for child in dest.iterdir() if dest.is_dir() else []:
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child, ignore_errors=True)
            else:
                child.unlink(missing_ok=True)
        raise
