"""Which binaries an FMU carries, and where each component of a system will run: in our process, in a
server process of ours (`isolation: process`), or in the win64 server under wine (`isolation: wine`,
chosen by itself for an FMU that has win64 binaries and none for this host).

Checked before anything is instantiated (`scenario.prepare` and `cosim.validate`), so that an FMU
that cannot run here is refused with one line saying which platforms it has and what to install,
and a `canBeInstantiatedOnlyOncePerProcess` FMU used twice in our process is refused naming the flag.
"""

from __future__ import annotations

import sys

from pvi_cosim.core import archive
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import System
from pvi_cosim.fmi.fmu import FmuInfo

#: what a component's `isolation` may say (None: decide from the FMU's binaries)
MODES = ("in-process", "process", "wine")
#: the binaries folders (FMI 2.0, FMI 3.0) per operating system
_FOLDERS = {"linux": ("linux64", "x86_64-linux"), "win32": ("win64", "x86_64-windows"),
            "darwin": ("darwin64", "x86_64-darwin")}
WINE_ADVICE = "install wine (Debian/Ubuntu: apt-get install wine64)"
_PLATFORMS: dict[tuple[str, int, int], list[str]] = {}


def host_folder(version: str) -> str:
    """The binaries folder of this operating system for an FMU of FMI `version`."""
    os_name = "win32" if sys.platform.startswith("win") else "darwin" if sys.platform == "darwin" else "linux"
    return _FOLDERS[os_name][0 if version == "2.0" else 1]


def win64_folder(version: str) -> str:
    return _FOLDERS["win32"][0 if version == "2.0" else 1]


def binary_platforms(info: FmuInfo) -> list[str]:
    """The binaries folders of `info`'s FMU that hold its co-simulation library, in archive order."""
    stat = info.path.stat()
    key = (str(info.path.resolve()), stat.st_mtime_ns, stat.st_size)
    if key not in _PLATFORMS:
        md = info.model_description
        ident = (md.coSimulation or md.modelExchange).modelIdentifier
        found: list[str] = []
        with archive.open_archive(info.path, "FMU") as zf:
            for name in zf.namelist():
                parts = name.split("/")
                if len(parts) == 3 and parts[0] == "binaries" and parts[2].rsplit(".", 1)[0] == ident \
                        and parts[2].rsplit(".", 1)[-1] in ("so", "dll", "dylib") and parts[1] not in found:
                    found.append(parts[1])
        _PLATFORMS[key] = found
    return list(_PLATFORMS[key])


def isolation_mode(requested: str | None, info: FmuInfo, wine_available: bool, key: str) -> str:
    """Where a component runs ("in-process", "process" or "wine"): what it asked for (`requested`,
    None: decide), or BadInput (one line under `key`) when the FMU cannot run that way here."""
    platforms = binary_platforms(info)
    host, win = host_folder(info.version), win64_folder(info.version)
    has = f"it has {', '.join(platforms)}" if platforms else "it has no binaries at all"
    name = info.path.name
    if requested == "wine" or (requested is None and host not in platforms and win in platforms):
        if win not in platforms:
            raise BadInput(f"{key}: isolation wine: {name} has no {win} binary ({has})")
        if not wine_available:
            raise BadInput(f"{key}: {name} has no {host} binary but a {win} one ({has}); it runs here under "
                           f"wine, out of process: {WINE_ADVICE}")
        return "wine"
    if host not in platforms:
        extra = f"; its {win} binary runs here under wine: drop `isolation: {requested}` or say `isolation: wine`" \
            if win in platforms else ""
        raise BadInput(f"{key}: {name} has no binary for this platform ({host}; {has}){extra}")
    return requested or "in-process"


def isolation_modes(system: System, infos: dict[str, FmuInfo], wine_available: bool,
                    where: str = "") -> dict[str, str]:
    """Where each component runs (`isolation_mode`), and the once-per-process rule checked:
    an FMU declaring canBeInstantiatedOnlyOncePerProcess may be in our process once."""
    prefix = f"{where}: " if where else ""
    modes: dict[str, str] = {}
    in_process: dict[tuple[str, str], str] = {}
    for comp in system.components:
        info = infos[comp.name]
        requested = getattr(comp, "isolation", None)
        key = f"{prefix}components.{comp.name}"
        if requested is not None and requested not in MODES:
            raise BadInput(f"{key}.isolation: {requested!r} is not one of {', '.join(MODES)}")
        me = info.interface(comp.interface) != "co-simulation"
        if requested not in (None, "in-process") and me:
            raise BadInput(f"{key}.isolation: {requested}: a Model Exchange unit runs in our process only (its "
                           "solver calls the FMU many times a step); use its co-simulation interface or no isolation")
        modes[comp.name] = isolation_mode(requested, info, wine_available, key)
        part = info.model_description.coSimulation or info.model_description.modelExchange
        if modes[comp.name] != "in-process" or not part.canBeInstantiatedOnlyOncePerProcess:
            continue
        identity = (info.model_description.guid or "", part.modelIdentifier)
        if identity in in_process:
            raise BadInput(f"{key}: {info.path.name} declares canBeInstantiatedOnlyOncePerProcess=\"true\" and "
                           f"components.{in_process[identity]} already instantiates it in this process; give "
                           f"one of them `isolation: process` (each then runs in a process of its own)")
        in_process[identity] = comp.name
    return modes
