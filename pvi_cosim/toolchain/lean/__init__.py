"""Our own FMI 2.0 co-simulation export layer for pythonfmu slaves (`lean/pvilean.c`).

pythonfmu 0.7's linux64 binary (its C++ export layer) costs about 0.4 us per FMI call on top of the
slave's Python: it builds Python lists of the value references and values, looks the slave's method
up by name through a format string, and builds attribute-name strings to look at the log queue, on
every call. `lean/pvilean.c` drives the same slave with the same statuses and log messages, but binds
the methods once, calls them with vectorcall, reuses the value-reference list and looks at the log
queue only when it is not empty.

`PVI_COSIM_EXPORT_LAYER` chooses the layer at FMU build time: `lean` (default) compiles it with the
C compiler against the build interpreter's headers and puts it in place of
`binaries/linux64/<model>.so`; `pythonfmu` keeps pythonfmu's binary. The win64 binary is
pythonfmu's either way. Without a C compiler or Python headers the lean layer cannot be built and
the FMU keeps pythonfmu's binary, with a warning. See docs/fmu-hosts.md.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from pvi_cosim.core.errors import BadInput
from pvi_cosim.toolchain import shim

SOURCE = Path(__file__).resolve().parent / "pvilean.c"
ENV = "PVI_COSIM_EXPORT_LAYER"
LAYERS = ("lean", "pythonfmu")


def layer() -> str:
    """The export layer asked for by $PVI_COSIM_EXPORT_LAYER (default `lean`)."""
    value = os.environ.get(ENV, "lean").strip().lower() or "lean"
    if value not in LAYERS:
        raise BadInput(f"${ENV}={value!r}: use one of {', '.join(LAYERS)}")
    return value


def _include_dir() -> Path | None:
    inc = sysconfig.get_paths().get("include")
    return Path(inc) if inc and (Path(inc) / "Python.h").is_file() else None


def unavailable_reason() -> str | None:
    """Why the lean layer cannot be built here (None if it can)."""
    if not sys.platform.startswith("linux"):
        return f"the lean layer is built for linux64 only; this platform is {sys.platform}"
    if shim.compiler() is None:
        return "no C compiler (gcc, cc or $CC)"
    if _include_dir() is None:
        return f"no Python.h for {sys.executable} (install the Python development headers)"
    return None


def recipe() -> str:
    """What the chosen layer depends on, for the build cache's content hash."""
    chosen = layer()
    if chosen != "lean":
        return chosen
    reason = unavailable_reason()
    if reason is not None:
        return f"lean-unavailable:{reason}"
    digest = hashlib.sha256(SOURCE.read_bytes()).hexdigest()
    return f"lean:{digest}:{_include_dir()}:{shim.compiler()}"


def compile_layer(dest: Path) -> Path:
    """Compile `lean/pvilean.c` into the shared library `dest`."""
    cc, inc = shim.compiler(), _include_dir()
    if cc is None or inc is None:
        raise RuntimeError(f"cannot build the lean export layer: {unavailable_reason()}")
    # libpython is not linked here, as with pythonfmu's binary: a Python host provides its symbols,
    # and for C hosts pvi_cosim.toolchain.shim adds libpython and the shim as NEEDED entries afterwards.
    cmd = [cc, "-std=c11", "-O2", "-Wall", "-fPIC", "-shared", "-fvisibility=hidden", f"-I{inc}", "-o", str(dest),
           str(SOURCE), "-lpthread"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"building the lean export layer failed: {' '.join(cmd)}\n{done.stderr}")
    return dest


def model_identifier(fmu: Path) -> str:
    """The co-simulation modelIdentifier in `fmu`'s model description (its binary's name)."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    if cs is None or not cs.get("modelIdentifier"):
        raise RuntimeError(f"{fmu}: no CoSimulation modelIdentifier")
    return str(cs.get("modelIdentifier"))


def apply(fmu: Path) -> bool:
    """Put the lean layer in place of `fmu`'s linux64 binary (rewrites the zip). False if it cannot."""
    fmu = Path(fmu)
    name = f"{shim.LINUX_BINARIES}{model_identifier(fmu)}.so"
    with zipfile.ZipFile(fmu) as zin:
        entries = [(info, zin.read(info.filename)) for info in zin.infolist()]
    if name not in {info.filename for info, _ in entries}:
        return False
    with tempfile.TemporaryDirectory(prefix="pvi-lean-") as tmp:
        binary = compile_layer(Path(tmp) / "layer.so").read_bytes()
    partial = fmu.with_suffix(".lean")
    with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zout:
        for info, data in entries:
            zout.writestr(info, binary if info.filename == name else data)
    os.replace(partial, fmu)
    return True


def layer_of(fmu: Path) -> str:
    """Which layer `fmu`'s linux64 binary is (behind the shim if there is one): `lean` or `pythonfmu`
    (by its exported marker)."""
    name = f"{shim.LINUX_BINARIES}{model_identifier(fmu)}.so"
    with zipfile.ZipFile(fmu) as z:
        behind_shim = shim.layer_name(name)
        data = z.read(behind_shim if behind_shim in z.namelist() else name)
    return "lean" if b"pvilean: could not initialize" in data else "pythonfmu"
