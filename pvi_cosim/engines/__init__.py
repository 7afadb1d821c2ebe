"""Engines: the masters that can run a `System`, behind one protocol and one registry.

Ours (`ours.py`, `pvi_cosim.cosim.master`) and OSP libcosim (`libcosim.py`) register here. The CLI's
`--engine` choices, the runner's capability checks and `simulate_with` all read the registry, so a
new engine is one module plus one `register(...)` line below (docs/architecture.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from pvi_cosim.core.errors import BadInput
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


class Engine(Protocol):
    """A master: `simulate(system, **kwargs)` takes `pvi_cosim.cosim.master.simulate`'s keyword
    arguments (those its capabilities allow) and returns the same `RunResult`."""

    name: str
    capabilities: Capabilities

    def simulate(self, system: System, **kwargs: Any) -> RunResult: ...


_REGISTRY: dict[str, Engine] = {}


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


def simulate_with(engine: str, system: System, **kwargs: Any) -> RunResult:
    """Run `system` with the named engine; BadInput for an unknown engine."""
    return get(engine).simulate(system, **kwargs)


def _register_builtins() -> None:
    from pvi_cosim.engines.libcosim import LibcosimEngine
    from pvi_cosim.engines.ours import OurEngine

    register(OurEngine())
    register(LibcosimEngine())


_register_builtins()
