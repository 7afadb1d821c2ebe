"""Our master (`pvi_cosim.cosim.master.simulate`) as an engine."""

from __future__ import annotations

from typing import Any

from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System
from pvi_cosim.cosim.master import simulate
from pvi_cosim.cosim.validate import ALGORITHMS
from pvi_cosim.engines.base import Capabilities


class OurEngine:
    name = "ours"
    capabilities = Capabilities(algorithms=ALGORITHMS, watchdog=True, observers=True, general=True)

    def simulate(self, system: System, **kwargs: Any) -> RunResult:
        return simulate(system, **kwargs)
