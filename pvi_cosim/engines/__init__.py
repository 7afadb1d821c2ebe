"""Masters that can run a `System`: ours (`pvi_cosim.cosim.master.simulate`) and peers used as cross-checks.

`simulate_with(engine, system, **kwargs)` takes the same keyword arguments as `master.simulate` and
returns the same `RunResult`, so the runner writes CSVs, metrics and figures the same way.
"""

from __future__ import annotations

from typing import Any

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System
from pvi_cosim.cosim.master import simulate

ENGINES = ("ours", "libcosim")


def simulate_with(engine: str, system: System, **kwargs: Any) -> RunResult:
    """Run `system` with the named master; BadInput for an unknown engine."""
    if engine == "ours":
        return simulate(system, **kwargs)
    if engine == "libcosim":
        from pvi_cosim.engines.libcosim import simulate_libcosim

        return simulate_libcosim(system, **kwargs)
    raise BadInput(f"--engine: {engine!r} is not one of {', '.join(ENGINES)}")
