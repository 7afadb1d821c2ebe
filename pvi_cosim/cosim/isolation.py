"""Units out of process: the `UnitKind` (`pvi_cosim.cosim.unit`) that runs a component in a server process
of ours (`RemoteInstance` on the linux64 server) or its win64 binary in our win64 server under wine,
as `Component.isolation` and the FMU's binaries decide (`fmi.platforms.isolation_mode`, checked by
`validate` before anything is instantiated).

A remote unit runs in the master's Real-only or typed Python loop, never in the C kernels (they call
FMU functions by address; a remote unit's are Python functions that talk to the server).
"""

from __future__ import annotations

import contextlib
import contextvars
import shutil
import sys
from collections.abc import Iterator
from typing import Any

from pvi_cosim.core.system import Component
from pvi_cosim.cosim.unit import UnitKind, register
from pvi_cosim.fmi import remote
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.fmi.platforms import host_folder, isolation_mode, win64_folder
from pvi_cosim.fmi.remote import RemoteInstance
from pvi_cosim.toolchain import server

_NOTED: set[str] = set()
#: the step timeout of the run whose units are being made (every call of a remote unit is bounded by it)
_TIMEOUT: contextvars.ContextVar[float | None] = contextvars.ContextVar("pvi_isolation_timeout", default=None)


@contextlib.contextmanager
def call_timeout(seconds: float | None) -> Iterator[None]:
    """Units made inside get `seconds` as the bound of each of their calls (the run's step timeout)."""
    token = _TIMEOUT.set(seconds)
    try:
        yield
    finally:
        _TIMEOUT.reset(token)


def mode(info: FmuInfo, component: Component) -> str:
    """Where `component` runs: "in-process", "process" or "wine"."""
    return isolation_mode(component.isolation, info, server.wine() is not None, f"components.{component.name}")


def open_remote(info: FmuInfo, component: Component, logging_on: Any) -> RemoteInstance:
    """Start the server for `component` and instantiate its FMU there."""
    how = mode(info, component)
    platform = "win64" if how == "wine" else "linux64"
    folder = win64_folder(info.version) if how == "wine" else host_folder(info.version)
    argv, env = server.command(platform)
    if how == "wine":
        if component.isolation is None and str(info.path) not in _NOTED:
            _NOTED.add(str(info.path))
            print(f"pvi-cosim: note: {component.name}: {info.path.name} has no {host_folder(info.version)} binary; "
                  f"running its {folder} binary under wine, in a server process", file=sys.stderr)
        setpriv = shutil.which("setpriv")
        if setpriv:  # the Windows process cannot ask Linux to end it with its parent: setpriv does
            argv = [setpriv, "--pdeathsig", "KILL", *argv]
    return RemoteInstance(info, component.name, argv=argv, env=env, platform=folder,
                          host_path=lambda p: server.host_path(platform, p), logging_on=logging_on,
                          timeout=_TIMEOUT.get())


def waiting_on_server() -> bool:
    """True while a remote unit waits for its server (also while it is being instantiated): its own
    timeout ends that call, so the step watchdog, which ends the whole process, leaves it to it."""
    return remote.waiting()


def _accepts(info: FmuInfo, component: Component) -> bool:
    return info.interface(component.interface) == "co-simulation" and mode(info, component) != "in-process"


register(UnitKind("out-of-process", _accepts, open_remote))
