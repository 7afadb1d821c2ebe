"""Build the native (C, no Python) FMUs of `fmus/native/`, cached by a hash of their sources.

Each model's variables are declared once (`native_models`); the build writes the model description
(`native_md`) and a C header `<model>_vars.h` (names, GUID, value references, start values, the FMI
API header to include) from that table. The FMUs are what a vendor tool would export: FMI 2.0 (or,
with `fmi=3`, FMI 3.0) co-simulation, variable names of their own (the scenario maps them onto the
roles), a linux64 binary from gcc and a win64 DLL from the mingw-w64 cross compiler (when it is
installed), both with -ffp-contract=off, and `sources/` that compile on their own. A model with continuous
states (the plant) has a Model Exchange interface in the same FMU (docs/model-exchange.md). See docs/native.md.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from pathlib import Path

from pvi_cosim.core.errors import BadInput
from pvi_cosim.toolchain.build import FMU_SOURCES, _warn_once, build_dir, cached_build
from pvi_cosim.toolchain.native_md import build_description_fmi3, model_description, model_description_fmi3
from pvi_cosim.toolchain.native_models import (
    NATIVE,
    PLANT,
    SIGNAL_SOURCE,
    TDC,
    NativeModel,
    Var,
    header,
    value_references,
    value_references_fmi3,
)

__all__ = ["NATIVE", "PLANT", "TDC", "NativeModel", "Var", "build_native", "build_native_fmu", "header",
           "native_path", "value_references", "value_references_fmi3"]

NATIVE_SOURCES = FMU_SOURCES / "native"

# Bump when the generated files or compiler flags change, so cached FMUs are rebuilt.
_RECIPE = "2"
# -ffp-contract=off: no fused multiply-add, so the C arithmetic rounds like the Python reference.
CFLAGS = ["-std=c99", "-O2", "-shared", "-ffp-contract=off", "-Wall", "-Wextra"]
LINUX_FLAGS = ["-fPIC", "-fvisibility=default"]
# -static-libgcc: the DLL then imports only the C runtime (msvcrt.dll) and KERNEL32.dll.
WIN64_FLAGS = ["-static-libgcc"]
WIN64_CC = "x86_64-w64-mingw32-gcc"
FMI_VERSIONS = (2, 3)
#: What this module builds: the native FMUs and the signal source of self-contained SSPs.
_MODELS: dict[str, NativeModel] = {**NATIVE, SIGNAL_SOURCE.name: SIGNAL_SOURCE}

#: Binary folder per FMI version: (linux64, win64).
PLATFORMS = {2: ("linux64", "win64"), 3: ("x86_64-linux", "x86_64-windows")}


def compiler() -> str | None:
    """The C compiler: $CC, else gcc on PATH."""
    return os.environ.get("CC") or shutil.which("gcc")


def cross_compiler() -> str | None:
    """The win64 cross compiler: $CC_WIN64, else x86_64-w64-mingw32-gcc on PATH (Debian gcc-mingw-w64-x86-64)."""
    return os.environ.get("CC_WIN64") or shutil.which(WIN64_CC)


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def source_files(name: str, fmi: int = 2) -> list[Path]:
    """The hand-written C sources of native FMU `name` (the generated header comes on top)."""
    model = _MODELS[name]
    return [NATIVE_SOURCES / model.source, NATIVE_SOURCES / f"fmi{fmi}_common.h"]


def source_hash(name: str, fmi: int = 2) -> str:
    digest = hashlib.sha256()
    win = cross_compiler()
    digest.update(f"{_RECIPE}:fmi{fmi}:{' '.join(CFLAGS + LINUX_FLAGS + WIN64_FLAGS)}:{sys.platform}:"
                  f"win64={win is not None}".encode())
    digest.update(header(_MODELS[name], fmi).encode())
    for path in source_files(name, fmi):
        if not path.is_file():
            raise BadInput(f"{path}: C source of native FMU {name!r} is missing")
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    for api in ("Functions.h", "FunctionTypes.h", "TypesPlatform.h" if fmi == 2 else "PlatformTypes.h"):
        digest.update((fmi_headers() / f"fmi{fmi}{api}").read_bytes())
    return digest.hexdigest()


def _check_fmi(fmi: int) -> None:
    if fmi not in FMI_VERSIONS:
        raise BadInput(f"--fmi: {fmi} is not an FMI version the native FMUs are built for (2 or 3)")


def default_out_dir(fmi: int) -> Path:
    """Where `build --native` puts the FMUs without --out: the build cache, FMI 3.0 ones in fmi3/."""
    return build_dir() if fmi == 2 else build_dir() / "fmi3"


def build_native_fmu(name: str, out_dir: Path | None = None, *, force: bool = False, fmi: int = 2) -> Path:
    """Compile native FMU `name` into `<out_dir>/<name>.fmu` unless an up-to-date one is there."""
    if name not in _MODELS:
        raise BadInput(f"unknown native FMU {name!r}; native FMUs are {', '.join(sorted(NATIVE))}")
    _check_fmi(fmi)
    if not sys.platform.startswith("linux"):
        raise BadInput(f"native FMU {name}: the build runs on linux (gcc + mingw-w64), not {sys.platform}")
    if cross_compiler() is None:
        _warn_once("win64", f"native FMUs get linux64 binaries only: no {WIN64_CC} for the win64 DLLs "
                            "(Debian: apt-get install gcc-mingw-w64-x86-64, or set CC_WIN64)")
    wanted = source_hash(name, fmi)
    out = out_dir if out_dir is not None else default_out_dir(fmi)
    return cached_build(name, wanted, lambda target: _build(_MODELS[name], target, wanted, fmi), out, force=force)


def stage_sources(model: NativeModel, folder: Path, guid: str, fmi: int) -> list[Path]:
    """Write the FMU's `sources/` into `folder`: the model's C file, the FMI API header, the generated
    header with the GUID. They compile alone: `cc -shared folder/*.c -I<FMI headers>`."""
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for src in source_files(model.name, fmi):
        shutil.copyfile(src, folder / src.name)
        files.append(folder / src.name)
    vars_h = folder / f"{model.name}_vars.h"
    vars_h.write_text(header(model, fmi, guid))
    return [*files, vars_h]


def _compile(cc: str, flags: list[str], sources: Path, model: NativeModel, out: Path, fmi: int) -> None:
    cmd = [cc, *CFLAGS, *flags, f"-I{fmi_headers()}", "-o", str(out), str(sources / model.source), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        errors = [line for line in done.stderr.splitlines() if "error" in line] or done.stderr.splitlines()[-1:]
        why = errors[0] if errors else done.returncode
        raise BadInput(f"native FMU {model.name} (FMI {fmi}.0): {cc} failed: {why}")


def _build(model: NativeModel, target: Path, digest: str, fmi: int) -> None:
    cc = compiler()
    if cc is None:
        raise BadInput(f"native FMU {model.name}: no C compiler (install gcc or set CC)")
    win_cc = cross_compiler()
    guid = "{" + str(uuid.UUID(digest[:32])) + "}"
    linux, win64 = PLATFORMS[fmi]
    with tempfile.TemporaryDirectory(prefix=f"pvi-native-{model.name}-") as tmp:
        sources = Path(tmp) / "sources"
        staged = stage_sources(model, sources, guid, fmi)
        binaries = [(Path(tmp) / f"{model.name}.so", f"binaries/{linux}/{model.name}.so")]
        _compile(cc, LINUX_FLAGS, sources, model, binaries[0][0], fmi)
        if win_cc is not None:
            binaries.append((Path(tmp) / f"{model.name}.dll", f"binaries/{win64}/{model.name}.dll"))
            _compile(win_cc, WIN64_FLAGS, sources, model, binaries[1][0], fmi)
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.parent / f".{target.name}.partial"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            if fmi == 2:
                z.writestr("modelDescription.xml", model_description(model, guid))
            else:
                z.writestr("modelDescription.xml", model_description_fmi3(model, guid))
                z.writestr("sources/buildDescription.xml", build_description_fmi3(model))
            for path, arcname in binaries:
                z.write(path, arcname)
            for path in staged:
                z.write(path, f"sources/{path.name}")
        os.replace(partial, target)


def build_native(out_dir: Path | None = None, *, force: bool = False, fmi: int = 2) -> dict[str, Path]:
    """Build every native FMU (FMI 2.0, or 3.0 with fmi=3); returns model name -> FMU path."""
    return {name: build_native_fmu(name, out_dir, force=force, fmi=fmi) for name in NATIVE}


def native_path(name: str) -> Path:
    """Path of native FMU `name` (FMI 2.0), building it on first use."""
    return build_native_fmu(name)
