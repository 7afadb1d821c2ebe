"""Build the C test FMUs of this folder (FMI 2.0 in fmi2/, FMI 3.0 in fmi3/; model
exchange in fmi2me/ and fmi3me/, whose model bodies in me/ both versions share) with gcc, and the
co-simulation ones' win64 binaries with the mingw-w64 cross compiler when it is installed.

Each model folder holds `model.c` and `modelDescription.xml`; the frame of its FMI version
(`frame.h`) and `stubs.c` supply the rest of the API. The headers are fmpy's (`fmpy/c-code`).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).parent
HEADERS = Path(fmpy.__file__).parent / "c-code"
PLATFORM = {"2.0": "linux64", "3.0": "x86_64-linux"}
WIN64 = {"2.0": "win64", "3.0": "x86_64-windows"}
#: models that call POSIX (chdir, raise(SIGKILL), sleep): no win64 DLL
POSIX_ONLY = {"Misbehave2"}


def compiler() -> str | None:
    """The C compiler to use ($CC or gcc), or None when there is none."""
    return shutil.which(os.environ.get("CC", "gcc"))


def cross_compiler() -> str | None:
    """The win64 cross compiler ($CC_WIN64 or x86_64-w64-mingw32-gcc), or None."""
    return shutil.which(os.environ.get("CC_WIN64", "x86_64-w64-mingw32-gcc"))


def models() -> dict[str, Path]:
    """Every model folder, by model identifier (= folder name)."""
    return {p.parent.name: p.parent for p in sorted(HERE.glob("fmi*/*/model.c"))}


def build(model_dir: Path, out_dir: Path, *, linux: bool = True) -> Path:
    """Compile one model into `out_dir/<identifier>-<hash>.fmu`, reusing a build of the same sources.
    `linux=False` leaves the linux64 binary out (an FMU that only runs here under wine)."""
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler ($CC or gcc) on PATH")
    md = ET.parse(model_dir / "modelDescription.xml").getroot()
    version = md.attrib["fmiVersion"]
    cs = md.find("CoSimulation")
    me = md.find("ModelExchange")
    assert cs is not None or me is not None, model_dir
    ident = (cs if cs is not None else me).attrib["modelIdentifier"]
    frame = model_dir.parent
    # the FMI 2.0 model-exchange frame (fmi2me/) defines every function fmpy resolves: no stubs
    sources = [model_dir / "model.c"] if cs is None and version == "2.0" else [model_dir / "model.c", HERE / "stubs.c"]
    win_cc = cross_compiler() if model_dir.name not in POSIX_ONLY and cs is not None else None
    digest = hashlib.sha256(f"win64={win_cc is not None}:linux={linux}".encode())
    for f in [*sources, frame / "frame.h", model_dir / "modelDescription.xml", *sorted((HERE / "me").glob("*.h"))]:
        digest.update(f.read_bytes())
    fmu = out_dir / ident / f"{digest.hexdigest()[:12]}" / f"{ident}.fmu"
    if fmu.is_file():
        return fmu
    with tempfile.TemporaryDirectory() as tmp:
        flags = ["-O1", "-std=gnu99", "-Wall", "-Werror", *(["-DFMI3"] if version == "3.0" else []),
                 *(["-DME_FRAME"] if cs is None else []), f"-I{frame}", f"-I{HEADERS}", *map(str, sources)]
        libs = []
        if linux:
            libs.append((Path(tmp) / f"{ident}.so", f"binaries/{PLATFORM[version]}/{ident}.so"))
            subprocess.run([cc, "-shared", "-fPIC", *flags, "-o", str(libs[-1][0])],
                           check=True, capture_output=True, text=True)
        if win_cc is not None:
            libs.append((Path(tmp) / f"{ident}.dll", f"binaries/{WIN64[version]}/{ident}.dll"))
            subprocess.run([win_cc, "-shared", "-static-libgcc", *flags, "-o", str(libs[-1][0])],
                           check=True, capture_output=True, text=True)
        fmu.parent.mkdir(parents=True, exist_ok=True)
        part = fmu.with_suffix(".part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(model_dir / "modelDescription.xml", "modelDescription.xml")
            for lib, arcname in libs:
                z.write(lib, arcname)
        part.replace(fmu)
    return fmu


def build_all(out_dir: Path) -> dict[str, Path]:
    """All C test FMUs, by model identifier."""
    return {name: build(d, out_dir) for name, d in models().items()}
