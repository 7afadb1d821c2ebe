"""Opening a component's unit where `Checked.isolation` says it runs: our process (`FmuInstance`), a
server process of ours (`RemoteInstance` on the linux64 server), or the win64 server under wine.

A remote unit runs in the master's Python loop or typed loop, never in the C kernel (the kernel
calls FMU functions by address; a remote unit's are Python functions that talk to the server).
"""

from __future__ import annotations

import shutil
import sys
from typing import Any

from pvi_cosim.cosim.validate import Checked
from pvi_cosim.fmi import remote
from pvi_cosim.fmi.fmu import FmuInstance
from pvi_cosim.fmi.platforms import host_folder, win64_folder
from pvi_cosim.fmi.remote import RemoteInstance
from pvi_cosim.toolchain import server

_NOTED: set[str] = set()


def open_unit(checked: Checked, name: str, logging_on: Any) -> FmuInstance | RemoteInstance:
    """Instantiate component `name` of a validated run where it runs."""
    info = checked.infos[name]
    mode = checked.isolation.get(name, "in-process")
    if mode == "in-process":
        return FmuInstance(info, name, logging_on=logging_on)
    platform = "win64" if mode == "wine" else "linux64"
    folder = win64_folder(info.version) if mode == "wine" else host_folder(info.version)
    argv, env = server.command(platform)
    if mode == "wine":
        component = checked.system.component(name)
        if component.isolation is None and str(info.path) not in _NOTED:
            _NOTED.add(str(info.path))
            print(f"pvi-cosim: note: {name}: {info.path.name} has no {host_folder(info.version)} binary; running its "
                  f"{folder} binary under wine, in a server process", file=sys.stderr)
        setpriv = shutil.which("setpriv")
        if setpriv:  # the Windows process cannot ask Linux to end it with its parent: setpriv does
            argv = [setpriv, "--pdeathsig", "KILL", *argv]
    return RemoteInstance(info, name, argv=argv, env=env, platform=folder,
                          host_path=lambda p: server.host_path(platform, p), logging_on=logging_on,
                          timeout=checked.spec.step_timeout)


def waiting_on_server() -> bool:
    """True while a remote unit waits for its server (also while it is being instantiated): its own
    timeout ends that call, so the step watchdog, which ends the whole process, leaves it to it."""
    return remote.waiting()
