"""Make pythonfmu FMUs load in C hosts (FMU Compliance Checker, OMSimulator, FMIL-based tools).

pythonfmu's linux64 binary uses libpython without linking it (pythonfmu issue #202), so a C host
fails with `undefined symbol: _Py_NoneStruct`. `patch_fmu` fixes a built FMU in place:

- it compiles `shim/pvishim.c` (with gcc) into `binaries/linux64/libpvishim.so`, with the build
  interpreter's libpython and home baked in;
- with patchelf it adds NEEDED entries on `libpvishim.so` and libpython (by soname) to every
  `binaries/linux64/*.so`, and a RUNPATH `$ORIGIN:<interpreter LIBDIR>` that finds both.

At load time the shim promotes libpython to RTLD_GLOBAL (needed by C-extension modules such as
`math`) and pins the build interpreter's home. In a process that already runs Python (fmpy,
libcosimpy) it does nothing. See docs/fmu-hosts.md.

Needs a shared libpython (Py_ENABLE_SHARED), gcc and patchelf (the PyPI wheel) at build time;
`unavailable_reason()` says why the patch cannot be applied here, and the FMU is then left as
pythonfmu built it (still fine for Python hosts).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

SHIM_SOURCE = Path(__file__).resolve().parent / "pvishim.c"
SHIM_NAME = "libpvishim.so"
LINUX_BINARIES = "binaries/linux64/"


@dataclass(frozen=True)
class PythonLib:
    """The build interpreter's shared libpython and home, as baked into the shim."""

    soname: str  # e.g. libpython3.11.so.1.0
    path: Path  # absolute path of that file
    libdir: Path  # its folder, put on the FMU binary's RUNPATH
    home: Path  # sys.base_prefix: PYTHONHOME for the embedded interpreter
    executable: Path | None = None  # the base interpreter (not a venv's): the embedded sys.executable


def python_lib() -> PythonLib | None:
    """The running interpreter's shared libpython, or None if it is linked statically."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    libdir = sysconfig.get_config_var("LIBDIR")
    if not soname or not libdir or not soname.startswith("libpython") or ".so" not in soname:
        return None
    path = Path(libdir) / soname
    if not path.is_file():
        return None
    base = Path(getattr(sys, "_base_executable", "") or sys.executable)
    executable = base if base.is_absolute() and base.is_file() else None
    return PythonLib(soname=soname, path=path, libdir=Path(libdir), home=Path(sys.base_prefix), executable=executable)


def compiler() -> str | None:
    """The C compiler used for the shim: $CC, else gcc, else cc on PATH."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    return shutil.which("gcc") or shutil.which("cc")


def patchelf() -> str | None:
    """patchelf: the PyPI wheel's binary beside this interpreter, else on PATH."""
    for folder in (Path(sys.executable).parent, Path(sysconfig.get_path("scripts"))):
        candidate = folder / "patchelf"
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    return shutil.which("patchelf")


def unavailable_reason() -> str | None:
    """Why FMUs built here cannot get the C-host patch (None if they can)."""
    if not sys.platform.startswith("linux"):
        return f"the C-host patch is for linux64 binaries; this platform is {sys.platform}"
    if python_lib() is None:
        return (f"the build interpreter {sys.executable} has no shared libpython (Py_ENABLE_SHARED="
                f"{sysconfig.get_config_var('Py_ENABLE_SHARED')}); C hosts cannot embed it")
    if compiler() is None:
        return "no C compiler (gcc, cc or $CC) to build the shim"
    if patchelf() is None:
        return "patchelf not found (pip install patchelf)"
    return None


def recipe() -> str:
    """What the patch depends on, for the build cache's content hash."""
    reason = unavailable_reason()
    if reason is not None:
        return f"no-c-host:{reason}"
    lib = python_lib()
    assert lib is not None
    digest = hashlib.sha256(SHIM_SOURCE.read_bytes()).hexdigest()
    return f"c-host:{digest}:{lib.path}:{lib.home}:{lib.executable}"


def _c_string(text: str, *, wide: bool = False) -> str:
    """A C string literal of `text`: non-ASCII as UTF-8 hex bytes, or (`wide`) a wchar_t literal with
    universal character names."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif " " <= ch < "\x7f":
            out.append(ch)
        elif wide:
            out.append(f"\\U{ord(ch):08x}")
        else:
            out.extend(f"\\x{b:02x}\"\"" for b in ch.encode())  # "" ends the hex escape
    return ('L"' if wide else '"') + "".join(out) + '"'


def build_shim(dest: Path, lib: PythonLib, cc: str) -> Path:
    """Compile the shim for `lib` into `dest` (a file path)."""
    with tempfile.TemporaryDirectory(prefix="pvi-shim-") as tmp:
        header = Path(tmp) / "pvishim_config.h"
        header.write_text(
            "/* written by pvi_cosim/shim.py */\n"
            f"#define PVI_LIBPYTHON_SONAME {_c_string(lib.soname)}\n"
            f"#define PVI_LIBPYTHON_PATH {_c_string(str(lib.path))}\n"
            f"#define PVI_PYTHON_HOME {_c_string(str(lib.home))}\n"
            f"#define PVI_PYTHON_HOME_W {_c_string(str(lib.home), wide=True)}\n"
            + (f"#define PVI_PYTHON_EXECUTABLE_W {_c_string(str(lib.executable), wide=True)}\n"
               if lib.executable else "")
        )
        cmd = [cc, "-std=c11", "-O2", "-Wall", "-fPIC", "-shared", f"-I{tmp}", "-o", str(dest),
               str(SHIM_SOURCE), "-ldl"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"building the shim failed: {' '.join(cmd)}\n{done.stderr}")
    return dest


def patch_binary(so: Path, lib: PythonLib, tool: str) -> None:
    """Add NEEDED libpvishim.so and libpython, and RUNPATH $ORIGIN:<LIBDIR>, to `so` in place."""
    cmd = [tool, "--add-needed", lib.soname, "--add-needed", SHIM_NAME,
           "--set-rpath", f"$ORIGIN:{lib.libdir}", str(so)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"patchelf failed on {so}: {' '.join(cmd)}\n{done.stderr}")


def patch_fmu(fmu: Path) -> bool:
    """Give `fmu`'s linux64 binaries the shim (rewrites the zip). False if not possible here."""
    if unavailable_reason() is not None:
        return False
    lib, cc, tool = python_lib(), compiler(), patchelf()
    assert lib is not None and cc is not None and tool is not None
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as zin:
        entries = [(info, zin.read(info.filename)) for info in zin.infolist()]
    data_of = {info.filename: data for info, data in entries}
    names = list(data_of)
    targets = [n for n in names if n.startswith(LINUX_BINARIES) and n.endswith(".so")
               and "/" not in n[len(LINUX_BINARIES):] and n != LINUX_BINARIES + SHIM_NAME]
    if not targets:
        return False
    with tempfile.TemporaryDirectory(prefix="pvi-patch-") as tmp:
        shim = build_shim(Path(tmp) / SHIM_NAME, lib, cc)
        patched: dict[str, bytes] = {}
        for name in targets:
            so = Path(tmp) / Path(name).name
            so.write_bytes(data_of[name])
            patch_binary(so, lib, tool)
            patched[name] = so.read_bytes()
        shim_bytes = shim.read_bytes()
    partial = fmu.with_suffix(".shim")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in entries:
            if info.filename == LINUX_BINARIES + SHIM_NAME:
                continue
            zout.writestr(info, patched.get(info.filename, data))
            if info.filename == targets[-1]:
                shim_info = zipfile.ZipInfo(LINUX_BINARIES + SHIM_NAME, date_time=info.date_time)
                shim_info.compress_type = zipfile.ZIP_DEFLATED
                shim_info.external_attr = 0o755 << 16
                zout.writestr(shim_info, shim_bytes)
    os.replace(partial, fmu)
    return True


def is_patched(fmu: Path) -> bool:
    """Whether `fmu` ships the shim."""
    with zipfile.ZipFile(fmu) as z:
        return LINUX_BINARIES + SHIM_NAME in z.namelist()


def describe() -> str:
    """What a C host needs for FMUs built by this interpreter (`python -m pvi_cosim.toolchain.shim`)."""
    reason = unavailable_reason()
    if reason is not None:
        return f"FMUs built here have no C-host support: {reason}"
    lib = python_lib()
    assert lib is not None
    return "\n".join([
        f"build interpreter:  {sys.executable} (Python {sys.version.split()[0]})",
        f"libpython (NEEDED): {lib.soname}, found through RUNPATH {lib.libdir}",
        f"pinned home:        {lib.home} (Py_SetPythonHome, unless PYTHONHOME is set)",
        f"sys.executable:     {lib.executable} (Py_SetProgramName, with the home)",
        f"shim compiler:      {compiler()}; patchelf: {patchelf()}",
        "A C host needs this same Python installation at this same path; no environment variable.",
    ])


if __name__ == "__main__":
    print(describe())
