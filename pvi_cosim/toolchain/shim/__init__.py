"""Make pythonfmu FMUs load in C hosts (FMU Compliance Checker, OMSimulator, FMIL-based tools).

pythonfmu's linux64 binary uses libpython without linking it (pythonfmu issue #202), so a C host
fails with `undefined symbol: _Py_NoneStruct`; and an embedded Python that cannot start (a broken
`encodings` on the host's PYTHONPATH, a wrong home, a missing libpython) kills the host inside
Py_Initialize. `patch_fmu` fixes a built FMU
in place:

- the export layer `binaries/linux64/<model>.so` (our lean one or pythonfmu's) moves to
  `<model>_python.so`, and patchelf gives it a NEEDED entry on libpython (by soname) and a RUNPATH
  `$ORIGIN:<interpreter LIBDIR>`;
- `shim/pvishim.c`, compiled with the build interpreter's libpython, version and home baked in,
  becomes `<model>.so`: it links no Python, so a host can always load it.

Its fmi2Instantiate loads libpython with RTLD_GLOBAL (needed by C-extension modules such as `math`),
takes the build interpreter's home (or $PVI_PYTHONHOME), checks that it has the standard library and
starts Python from an isolated PyConfig (the host's PYTHON* variables and user site ignored), checking
every PyStatus; if anything fails it logs why (which Python, which home, Python's own message, what
to install or set) and returns NULL.
Otherwise it loads the layer and forwards every FMI call to it. In a process that already runs
Python (fmpy, libcosimpy) it only forwards. See docs/fmu-hosts.md.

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
LAYER_SUFFIX = "_python.so"  # <model>.so is the shim, <model>_python.so the export layer behind it
LINUX_BINARIES = "binaries/linux64/"


@dataclass(frozen=True)
class PythonLib:
    """The build interpreter's shared libpython and home, as baked into the shim."""

    soname: str  # e.g. libpython3.11.so.1.0
    path: Path  # absolute path of that file
    libdir: Path  # its folder, put on the FMU binary's RUNPATH
    home: Path  # sys.base_prefix: PYTHONHOME for the embedded interpreter
    executable: Path | None = None  # the base interpreter (not a venv's): the embedded sys.executable
    version: str = f"{sys.version_info[0]}.{sys.version_info[1]}"  # lib/python<version>/ holds the stdlib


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
            f"#define PVI_PYTHON_VERSION {_c_string(lib.version)}\n"
            f"#define PVI_PYTHON_HOME {_c_string(str(lib.home))}\n"
            f"#define PVI_PYTHON_HOME_W {_c_string(str(lib.home), wide=True)}\n"
            + (f"#define PVI_PYTHON_EXECUTABLE_W {_c_string(str(lib.executable), wide=True)}\n"
               if lib.executable else "")
        )
        # RUNPATH (new dtags) on LIBDIR: dlopen(soname) from the shim searches it; -fvisibility=hidden
        # keeps everything but the FMI functions private
        cmd = [cc, "-std=c11", "-O2", "-Wall", "-Wextra", "-fPIC", "-shared", "-fvisibility=hidden",
               f"-I{tmp}", f"-I{_fmi_headers()}", f"-I{sysconfig.get_paths()['include']}",
               f"-Wl,--enable-new-dtags,-rpath,{lib.libdir}", "-o", str(dest),
               str(SHIM_SOURCE), "-ldl", "-lpthread"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"building the shim failed: {' '.join(cmd)}\n{done.stderr}")
    return dest


def _fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def patch_binary(so: Path, lib: PythonLib, tool: str) -> None:
    """Add NEEDED libpython and RUNPATH $ORIGIN:<LIBDIR> to the export layer `so` in place."""
    cmd = [tool, "--add-needed", lib.soname, "--set-rpath", f"$ORIGIN:{lib.libdir}", str(so)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"patchelf failed on {so}: {' '.join(cmd)}\n{done.stderr}")


def patch_fmu(fmu: Path, lib: PythonLib | None = None) -> bool:
    """Put the shim in front of `fmu`'s linux64 export layer (rewrites the zip). False if not possible here.

    `lib` overrides the libpython baked into the shim (tests use one that cannot be found)."""
    if unavailable_reason() is not None:
        return False
    lib, cc, tool = lib or python_lib(), compiler(), patchelf()
    assert lib is not None and cc is not None and tool is not None
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as zin:
        entries = [(info, zin.read(info.filename)) for info in zin.infolist()]
    names = {info.filename for info, _ in entries}
    targets = {n for n in names if n.startswith(LINUX_BINARIES) and n.endswith(".so")
               and "/" not in n[len(LINUX_BINARIES):] and not n.endswith(LAYER_SUFFIX)
               and n[:-3] + LAYER_SUFFIX not in names}
    if not targets:
        return False
    with tempfile.TemporaryDirectory(prefix="pvi-patch-") as tmp:
        shim = build_shim(Path(tmp) / "pvishim.so", lib, cc).read_bytes()
        layers: dict[str, bytes] = {}
        for info, data in entries:
            if info.filename in targets:
                so = Path(tmp) / "layer.so"
                so.write_bytes(data)
                patch_binary(so, lib, tool)
                layers[info.filename] = so.read_bytes()
    partial = fmu.with_suffix(".shim")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in entries:
            if info.filename not in targets:
                zout.writestr(info, data)
                continue
            zout.writestr(info, shim)
            layer_info = zipfile.ZipInfo(info.filename[:-3] + LAYER_SUFFIX, date_time=info.date_time)
            layer_info.compress_type = zipfile.ZIP_DEFLATED
            layer_info.external_attr = 0o755 << 16
            zout.writestr(layer_info, layers[info.filename])
    os.replace(partial, fmu)
    return True


def layer_name(binary: str) -> str:
    """The export layer behind the shim `binaries/linux64/<model>.so`."""
    return binary[:-3] + LAYER_SUFFIX


def is_patched(fmu: Path) -> bool:
    """Whether `fmu`'s linux64 binary is the shim (with the export layer beside it)."""
    with zipfile.ZipFile(fmu) as z:
        return any(n.startswith(LINUX_BINARIES) and n.endswith(LAYER_SUFFIX) for n in z.namelist())


def describe() -> str:
    """What a C host needs for FMUs built by this interpreter (`python -m pvi_cosim.toolchain.shim`)."""
    reason = unavailable_reason()
    if reason is not None:
        return f"FMUs built here have no C-host support: {reason}"
    lib = python_lib()
    assert lib is not None
    return "\n".join([
        f"build interpreter:  {sys.executable} (Python {sys.version.split()[0]})",
        f"libpython:          {lib.soname} (Python {lib.version}), found through RUNPATH {lib.libdir}",
        f"home:               {lib.home} (isolated PyConfig; host PYTHON* ignored; PVI_PYTHONHOME overrides)",
        f"sys.executable:     {lib.executable} (the PyConfig's program name, with the home)",
        f"shim compiler:      {compiler()}; patchelf: {patchelf()}",
        "A C host needs this same Python installation at this same path; no environment variable.",
    ])


if __name__ == "__main__":
    print(describe())
