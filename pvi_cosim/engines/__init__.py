"""Engines: the masters that can run a `System`, behind one protocol and one registry.

Ours (`ours.py`, `pvi_cosim.cosim.master`) and OSP libcosim (`libcosim.py`) register here. The CLI's
`--engine` choices, the runner's capability checks and `simulate_with` all read the registry, so a
new engine is one module plus one entry in `_REGISTRY` below (docs/architecture.md).
"""

from __future__ import annotations

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import System
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.engines.base import Capabilities, Engine
from pvi_cosim.engines.libcosim import LibcosimEngine
from pvi_cosim.engines.ours import OurEngine

__all__ = ["Capabilities", "Engine", "get", "names", "register", "simulate_with"]


_REGISTRY: dict[str, Engine] = {e.name: e for e in (OurEngine(), LibcosimEngine())}


def register(engine: Engine) -> None:
    _REGISTRY[engine.name] = engine


def names() -> list[str]:
    """The registered engines' names, ours first."""
    return list(_REGISTRY)


def get(name: str) -> Engine:
    """The engine called `name`; BadInput naming the choices otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise BadInput(f"--engine: {name!r} is not one of {', '.join(_REGISTRY)}") from None


def simulate_with(engine: str, system: System, options: RunOptions) -> RunResult:
    """Run `system` under `options` with the named engine; BadInput for an unknown engine."""
    return get(engine).simulate(system, options)


