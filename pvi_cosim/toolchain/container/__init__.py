"""Build the C runtime of closed-loop container FMUs (`pvicontainer.c`, docs/ssp.md) for linux64 and win64.

gcc gives the linux64 shared library, the mingw-w64 cross compiler (when installed) the win64 DLL; both
with -ffp-contract=off like the native FMUs, although the runtime itself only copies doubles and forms
t_k = start + k * step. No Python is linked or loaded by the runtime. Builds are cached in the build
folder under a hash of the source and the flags.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

from pvi_cosim.core.errors import BadInput
from pvi_cosim.toolchain.build import build_dir
from pvi_cosim.toolchain.native import CFLAGS, LINUX_FLAGS, WIN64_FLAGS, compiler, cross_compiler, fmi_headers

SOURCE = Path(__file__).with_name("pvicontainer.c")
#: FMI 2.0 platform folder -> file suffix of the binary.
SUFFIX = {"linux64": ".so", "win64": ".dll"}


def platforms() -> list[str]:
    """The platforms this machine can build the runtime for (linux64 needs gcc, win64 mingw-w64)."""
    return [p for p, cc in (("linux64", compiler()), ("win64", cross_compiler())) if cc is not None]


def _command(platform: str, out: Path) -> list[str]:
    cc = compiler() if platform == "linux64" else cross_compiler()
    if cc is None:
        raise BadInput(f"export-fmu: no C compiler for {platform} (install gcc, or mingw-w64 for win64)")
    flags = LINUX_FLAGS if platform == "linux64" else WIN64_FLAGS
    libs = ["-ldl", "-lm"] if platform == "linux64" else []
    return [cc, *CFLAGS, *flags, f"-I{fmi_headers()}", "-o", str(out), str(SOURCE), *libs]


def runtime(platform: str) -> Path:
    """The runtime's binary for `platform` ("linux64" or "win64"), compiled on first use."""
    probe = _command(platform, Path("OUT"))
    digest = hashlib.sha256(SOURCE.read_bytes() + " ".join(probe).encode()).hexdigest()[:16]
    target = build_dir() / "container" / f"pvicontainer-{digest}-{platform}{SUFFIX[platform]}"
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pvi-container-", dir=target.parent) as tmp:
        out = Path(tmp) / target.name
        done = subprocess.run(_command(platform, out), capture_output=True, text=True)
        if done.returncode != 0:
            first = next((ln for ln in done.stderr.splitlines() if "error" in ln), done.stderr.strip()[:300])
            raise BadInput(f"export-fmu: building the container runtime for {platform} failed: {first}")
        os.replace(out, target)  # atomic: a concurrent build finds a whole file or none
    return target
