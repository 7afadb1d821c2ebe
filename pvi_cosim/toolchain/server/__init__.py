"""Our FMU server program (`server/fmuserver.c`), built for the host and for win64, and how to start it.

The server runs one FMU instance in a process of its own (`pvi_cosim.fmi.remote` is its client). It is
compiled at first use into the build cache, keyed by a hash of the source, the flags and the compiler,
under a lock (sweep workers build once): with gcc for linux64, and with the mingw-w64 cross compiler
for win64 (`-static`: the exe needs no runtime DLL under wine). `command(platform)` is the argv that
starts it: the linux64 server directly, the win64 one through wine with its own prefix in the build
cache (created on first use, which takes a few seconds).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from pvi_cosim.core.errors import BadInput

SOURCE = Path(__file__).resolve().parent / "fmuserver.c"
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra"]
PLATFORM_FLAGS = {"linux64": ["-ldl"], "win64": ["-static"]}
WIN64_CC = "x86_64-w64-mingw32-gcc"
WINE_ADVICE = "install wine (Debian/Ubuntu: apt-get install wine64; Fedora: dnf install wine)"
MINGW_ADVICE = "install the mingw-w64 cross compiler (Debian/Ubuntu: apt-get install gcc-mingw-w64-x86-64)"


def compiler(platform: str) -> str | None:
    """The C compiler for `platform` (linux64: $CC or gcc; win64: $CC_WIN64 or the mingw-w64 gcc)."""
    if platform == "win64":
        return os.environ.get("CC_WIN64") or shutil.which(WIN64_CC)
    return os.environ.get("CC") or shutil.which("gcc")


def wine() -> str | None:
    """The wine loader, or None when wine is not installed."""
    for name in ("wine64", "wine"):
        found = shutil.which(name)
        if found:
            return found
    return "/usr/lib/wine/wine64" if os.access("/usr/lib/wine/wine64", os.X_OK) else None


def _key(cc: str, platform: str) -> str:
    digest = hashlib.sha256()
    digest.update(f"{cc}:{platform}:{' '.join(CFLAGS + PLATFORM_FLAGS[platform])}:".encode())
    digest.update(SOURCE.read_bytes())
    return digest.hexdigest()[:20]


def executable(platform: str) -> Path:
    """The server built for `platform` ("linux64" or "win64"); BadInput saying what to install."""
    from pvi_cosim.toolchain.build import _locked, build_dir

    cc = compiler(platform)
    if cc is None:
        need = MINGW_ADVICE if platform == "win64" else "install gcc (or set CC)"
        raise BadInput(f"the {platform} FMU server cannot be built: no C compiler; {need}")
    out_dir = build_dir() / "server"
    suffix = ".exe" if platform == "win64" else ""
    target = out_dir / f"fmuserver-{platform}-{_key(cc, platform)}{suffix}"
    if target.is_file():
        return target
    with _locked(out_dir / ".server.lock"):
        if target.is_file():
            return target
        fd, partial = tempfile.mkstemp(dir=out_dir, prefix=".fmuserver-", suffix=".partial")
        os.close(fd)
        try:
            done = subprocess.run([cc, *CFLAGS, "-o", partial, str(SOURCE), *PLATFORM_FLAGS[platform]],
                                  capture_output=True, text=True, timeout=300)
            if done.returncode != 0:
                raise BadInput(f"building the {platform} FMU server with {cc} failed: "
                               f"{done.stderr.strip()[-300:]}")
            os.chmod(partial, 0o755)
            os.replace(partial, target)
        finally:
            if os.path.exists(partial):
                os.unlink(partial)
    return target


def wine_env() -> dict[str, str]:
    """The environment the win64 server runs in: our own prefix, no debug output, no GUI prompts."""
    from pvi_cosim.core.resources import user_cache

    user_cache().mkdir(parents=True, exist_ok=True)  # wine creates the prefix, not the folders above it
    env = dict(os.environ)
    env.update({"WINEPREFIX": str(user_cache() / "wineprefix"), "WINEDEBUG": "-all",
                "WINEDLLOVERRIDES": "mscoree,mshtml=", "WINEARCH": "win64"})
    env.pop("DISPLAY", None)
    return env


def command(platform: str) -> tuple[list[str], dict[str, str] | None]:
    """argv and environment (None: ours) that start the server for `platform`."""
    exe = executable(platform)
    if platform != "win64":
        return [str(exe)], None
    loader = wine()
    if loader is None:
        raise BadInput(f"win64 binaries need wine to run here: {WINE_ADVICE}")
    return [loader, str(exe)], wine_env()


def host_path(platform: str, path: Path) -> str:
    """`path` as the server sees it: itself on Linux, `Z:\\...` under wine (wine maps Z: to /)."""
    if platform != "win64":
        return str(path)
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")
