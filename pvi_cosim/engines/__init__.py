"""Masters that can run a `System`: ours (`pvi_cosim.master.simulate`) and peers used as cross-checks.

`simulate_with(engine, system, **kwargs)` takes the same keyword arguments as `master.simulate` and
returns the same `RunResult`, so the runner writes CSVs, metrics and figures the same way.
"""

from __future__ import annotations

from typing import Any

from ..errors import BadInput
from ..master import RunResult, simulate
from ..system import System

ENGINES = ("ours", "libcosim")


def simulate_with(engine: str, system: System, **kwargs: Any) -> RunResult:
    """Run `system` with the named master; BadInput for an unknown engine."""
    if engine == "ours":
        return simulate(system, **kwargs)
    if engine == "libcosim":
        from .libcosim import simulate_libcosim

        return simulate_libcosim(system, **kwargs)
    raise BadInput(f"--engine: {engine!r} is not one of {', '.join(ENGINES)}")
