"""The unit seam: what the master's algorithms call on one simulation unit, and how units are made.

A *unit* is one component of a system as the master drives it: today an FMI 2.0 / 3.0 co-simulation
FMU loaded by fmpy in this process (`pvi_cosim.fmi.fmu.FmuInstance`, the first implementation).
Model Exchange FMUs under a solver and FMUs hosted in another process plug in here as further
implementations: they register a `UnitKind` (`register`) and the `Execution` makes their units
through `make_unit`; nothing else in the master changes.

The contract (`Unit` below) — every method may be called only in the order the FMI standard allows:

1. **Construction** instantiates (fmi2Instantiate / fmi3InstantiateCoSimulation or its equivalent).
   A failure raises `SimulationError` naming the component; the unit frees what it took.
2. `initialize(start, stop, parameters, inputs, tolerance)`: setup experiment, parameters and start
   values, enter initialization mode, `inputs` (the signals at `start`), exit initialization mode.
3. `typed_port(names) -> Port`: a reusable batch of variables (any scalar type, by value
   reference, grouped by type) with its own buffers. `Port.set()` writes the buffers into the unit,
   `Port.get()` reads the unit into them; both return None or `(FMI function name, status)` of the
   first call worse than warning. `Port.slot(name)` is `(memoryview, index, FmiType)`: where the
   variable's value lives between calls (the master copies connections through these views).
   An array variable occupies `Port.width(name)` consecutive slots from its index.
4. `do_step(t, h)`: advance from `t` over `h`. It returns normally when the step completed, raises
   `FinishedEarly` when the unit ended the simulation as the standard lets it (FMI 2.0: fmi2Discard
   with fmi2GetBooleanStatus(fmi2Terminated) true, the step not completed; FMI 3.0:
   terminateSimulation, the step completed), and raises the error of `fail()` otherwise. While the
   call runs `in_step` is True (the step watchdog reads it from another thread).
5. `get_state()` / `set_state(state)`: fmi2GetFMUstate / fmi2SetFMUstate or their equivalent.
6. `fail(what, status, detail) -> SimulationError`: marks the unit failed (afterwards only `close`
   is called) and makes the error to raise: the component, the call, the status, `time`, `log_tail()`.
7. `close()`: terminate (if initialized and not failed), free, remove extracted files; idempotent
   and safe on every path (a fatal unit is abandoned, never freed). `remove_files()` removes the
   files only (a process about to exit with this unit stuck in a call).

Attributes: `name` (the component), `version` ("2.0" / "3.0": names the calls in messages),
`time` (the unit's time; the master sets it before raising a failure found outside the unit),
`log` (the FMU's messages, newest last, bounded), `in_step`.

**Fast path (optional).** A unit whose `fast` is a `pvi_cosim.fmi.fmu.FastPath` (the raw C
addresses of fmi2SetReal / fmi2DoStep / fmi2GetReal and the component pointer) and whose `port(names)`
gives a `RealPort` can be run by the C kernel and the Real-only Python loop; a unit with
`fast = None` runs in the typed loop. A unit kind that has C entry points with FMI 2.0's signatures
(an out-of-process client with C stubs, say) can offer the fast path too.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from pvi_cosim.core.errors import FinishedEarly, SimulationError
from pvi_cosim.core.system import Component
from pvi_cosim.fmi.fmu import FmuInfo, FmuInstance
from pvi_cosim.fmi.types import FmiType

__all__ = ["FinishedEarly", "Port", "Unit", "UnitKind", "kinds", "make_unit", "register"]


@runtime_checkable
class Port(Protocol):
    """A batch of one unit's variables, by type, with preallocated buffers (see the module's contract)."""

    names: list[str]

    @property
    def size(self) -> int: ...

    def slot(self, name: str) -> tuple[memoryview, int, FmiType]: ...

    def width(self, name: str) -> int: ...

    def set(self) -> tuple[str, int] | None: ...

    def get(self) -> tuple[str, int] | None: ...


@runtime_checkable
class Unit(Protocol):
    """One simulation unit as the master drives it (see the module's contract)."""

    name: str
    version: str
    time: float
    log: deque[str]
    in_step: bool
    fast: Any

    def initialize(self, start: float, stop: float | None, parameters: dict[str, Any],
                   inputs: dict[str, Any] | None = None, tolerance: float | None = None) -> None: ...

    def typed_port(self, names: Sequence[str]) -> Port: ...

    def do_step(self, t: float, h: float) -> None: ...

    def get_state(self) -> Any: ...

    def set_state(self, state: Any) -> None: ...

    def fail(self, what: str, status: int | None = None, detail: str | None = None) -> SimulationError: ...

    def log_tail(self, n: int = 3) -> str: ...

    def close(self) -> None: ...

    def remove_files(self) -> None: ...


#: make(info, component, logging_on) -> Unit
Factory = Callable[[FmuInfo, Component, Any], Unit]


@dataclass(frozen=True)
class UnitKind:
    """A way to run a component: `accepts(info, component)` says whether this kind runs it; the
    first registered kind that accepts a component makes its unit with `make`."""

    name: str
    accepts: Callable[[FmuInfo, Component], bool]
    make: Factory


def _cs_in_process(info: FmuInfo, component: Component, logging_on: Any) -> Unit:
    return FmuInstance(info, component.name, logging_on=logging_on)


def _model_exchange(info: FmuInfo, component: Component, logging_on: Any) -> Unit:
    from pvi_cosim.fmi.me_unit import MeInstance

    return MeInstance(info, component.name, solver=component.solver, logging_on=logging_on)


#: the fmpy-backed co-simulation unit accepts every component it can load: it is tried last
_FALLBACK = UnitKind("co-simulation", lambda info, comp: True, _cs_in_process)
#: a Model Exchange FMU (or `interface: model-exchange`) runs through its solver (docs/model-exchange.md)
_ME = UnitKind("model-exchange", lambda info, comp: info.interface(comp.interface) == "model-exchange",
               _model_exchange)
_KINDS: list[UnitKind] = [_ME]


def register(kind: UnitKind) -> None:
    """Add a unit kind; it is asked before the kinds registered earlier and before the default."""
    global _KINDS
    _KINDS = [kind, *[k for k in _KINDS if k.name != kind.name]]


def kinds() -> list[UnitKind]:
    """The unit kinds in the order they are asked (the default co-simulation kind last)."""
    return [*_KINDS, _FALLBACK]


def make_unit(info: FmuInfo, component: Component, logging_on: Any = False) -> Unit:
    """The unit that runs `component` (its FMU read into `info`), from the first kind that accepts it."""
    for kind in kinds():
        if kind.accepts(info, component):
            return kind.make(info, component, logging_on)
    raise AssertionError("the default unit kind accepts every component")  # pragma: no cover
