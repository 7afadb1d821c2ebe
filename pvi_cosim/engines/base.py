"""What an engine is: a name, its capabilities and `simulate`. The registry is `pvi_cosim.engines`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System


@dataclass(frozen=True)
class Capabilities:
    """What an engine can do beyond the common `simulate` arguments."""

    algorithms: tuple[str, ...]
    #: a per-step watchdog (`step_timeout`, `on_timeout`)
    watchdog: bool = False
    #: custom observers called after every step
    observers: bool = False
    #: every FMI 2.0 / 3.0 variable type, FMI 3.0 FMUs, `tolerance` and `fmu_logging`
    general: bool = False


class Engine(Protocol):
    """A master: `simulate(system, **kwargs)` takes `pvi_cosim.cosim.master.simulate`'s keyword
    arguments (those its capabilities allow) and returns the same `RunResult`."""

    name: str
    capabilities: Capabilities

    def simulate(self, system: System, **kwargs: Any) -> RunResult: ...
