"""Our master (`pvi_cosim.cosim.execution.Execution`) as an engine."""

from __future__ import annotations

from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System
from pvi_cosim.cosim.master import run
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.cosim.validate import ALGORITHMS
from pvi_cosim.engines.base import Capabilities


class OurEngine:
    name = "ours"
    capabilities = Capabilities(algorithms=ALGORITHMS, watchdog=True, observers=True, general=True, multirate=True)

    def simulate(self, system: System, options: RunOptions) -> RunResult:
        return run(system, options)
