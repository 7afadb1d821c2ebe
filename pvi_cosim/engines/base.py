"""What an engine is: a name, its capabilities and `simulate`. The registry is `pvi_cosim.engines`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System
from pvi_cosim.cosim.options import RunOptions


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
    #: components stepping at their own rate (`Component.step`)
    multirate: bool = False


class Engine(Protocol):
    """A master: `simulate(system, options)` runs `system` under the `RunOptions` (those its
    capabilities allow; it refuses the others with BadInput) and returns a `RunResult`."""

    name: str
    capabilities: Capabilities

    def simulate(self, system: System, options: RunOptions) -> RunResult: ...
