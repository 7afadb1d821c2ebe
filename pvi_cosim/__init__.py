"""pvi-cosim: FMI co-simulation of an active pneumatic vibration isolator with Time Delay Control.

The public API (everything else is internal and may move)::

    from pvi_cosim import Scenario, run_scenario
    run = run_scenario(Scenario.load("scenarios/hammer.yaml"), "results/hammer")
    print(run.status, run.cases[1].metrics["settling_time_2pct_s"])

- `Scenario.load(path, overrides)`: a checked YAML scenario (`--set`-style overrides).
- `run_scenario(scenario, out_dir, ...)`: every case; CSVs, metrics.json and figures in `out_dir`.
- `simulate(system, stop=..., ...)`: one `System` through our master; returns a `RunResult`.
- `Execution(system, RunOptions(stop=...))`: the master as an object to build, initialize, step
  (`step`, `simulate_until`), observe and read (`value`, `result`); `RunOptions`: a run's options.
- `RunResult`, `System`, `Component`, `Connection`, `VarRef`: plain data.
- `PviCosimError` and its kinds `BadInput` (exit 2), `SimulationError`, `OutputError` (exit 1).

Names are imported on first use, so `import pvi_cosim` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_EXPORTS = {
    "Scenario": "pvi_cosim.scenario.schema",
    "run_scenario": "pvi_cosim.app.runner",
    "simulate": "pvi_cosim.cosim.master",
    "Execution": "pvi_cosim.cosim.execution",
    "RunOptions": "pvi_cosim.cosim.options",
    "RunResult": "pvi_cosim.core.results",
    "System": "pvi_cosim.core.system",
    "Component": "pvi_cosim.core.system",
    "Connection": "pvi_cosim.core.system",
    "VarRef": "pvi_cosim.core.system",
    "PviCosimError": "pvi_cosim.core.errors",
    "BadInput": "pvi_cosim.core.errors",
    "SimulationError": "pvi_cosim.core.errors",
    "OutputError": "pvi_cosim.core.errors",
}

__all__ = ["__version__", "Scenario", "run_scenario", "simulate", "Execution", "RunOptions", "RunResult", "System",
           "Component", "Connection", "VarRef", "PviCosimError", "BadInput", "SimulationError", "OutputError"]

if TYPE_CHECKING:
    from pvi_cosim.app.runner import run_scenario
    from pvi_cosim.core.errors import BadInput, OutputError, PviCosimError, SimulationError
    from pvi_cosim.core.results import RunResult
    from pvi_cosim.core.system import Component, Connection, System, VarRef
    from pvi_cosim.cosim.execution import Execution
    from pvi_cosim.cosim.master import simulate
    from pvi_cosim.cosim.options import RunOptions
    from pvi_cosim.scenario.schema import Scenario


def _version() -> str:
    # Looked up on first use: importlib.metadata costs about 0.1 s, which every `pvi-cosim` process
    # would otherwise spend before it can handle a Ctrl-C (pvi_cosim.app.entry).
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pvi-cosim")
    except PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        globals()[name] = value = _version()
        return value
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'pvi_cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
