"""A co-simulation system as plain data: components, connections, external inputs.

Scenarios (YAML) and SSP archives both become a `System`; the master runs a `System`. Nothing here
loads an FMU binary.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class VarRef:
    """`component.variable`."""

    component: str
    variable: str

    def __str__(self) -> str:
        return f"{self.component}.{self.variable}"

    @classmethod
    def parse(cls, text: str) -> VarRef:
        component, sep, variable = text.partition(".")
        if not sep or not component or not variable:
            raise ValueError(f"{text!r} is not of the form component.variable")
        return cls(component, variable)


#: the interfaces a component can run through ("auto": co-simulation when the FMU has it, else model exchange)
INTERFACES = ("auto", "co-simulation", "model-exchange")
#: the solvers of a model-exchange component: CVode (variable step, BDF) and fixed-step explicit methods
SOLVER_METHODS = ("cvode", "euler", "rk4")


@dataclass(frozen=True)
class SolverOptions:
    """How a model-exchange component is integrated over each communication interval (docs/model-exchange.md).

    `rtol`/`atol`: CVode's tolerances (default: the run's tolerance, else the FMU's DefaultExperiment one,
    else 1e-6; `atol` default rtol times each state's nominal value). `max_step`: CVode's largest step
    (default: no limit inside the interval); for euler and rk4 the step itself (default: the
    communication step), shortened so that a whole number of steps fills the interval.
    """

    method: str = "cvode"
    rtol: float | None = None
    atol: float | None = None
    max_step: float | None = None


@dataclass
class Component:
    """One FMU in the system: its instance name, file, parameter values (by variable name) and rate;
    the interface it runs through and, for model exchange, its solver.

    `isolation`: where it runs, "in-process", "process" (a server process of ours) or "wine" (the
    win64 binary in our win64 server under wine); None decides from the FMU's binaries (docs/fmu-hosts.md).
    """

    name: str
    fmu: Path
    parameters: dict[str, Any] = field(default_factory=dict)
    #: its communication step [s], a whole multiple of the run's base step (None: the base step)
    step: float | None = None
    interface: str = "auto"
    solver: SolverOptions = field(default_factory=SolverOptions)
    isolation: str | None = None


@dataclass(frozen=True)
class Connection:
    """The output `source` drives the input `target` at every communication point.

    `convert` ("round": a float drives an integer or Boolean input; "real": an integer or Boolean
    drives a float input) and `scale` (a factor on a float value, e.g. 0.001 from mm to m) are the
    explicit conversions of docs/scenarios.md; without them the types and units must agree.
    """

    source: VarRef
    target: VarRef
    convert: str | None = None
    scale: float | None = None


@dataclass
class System:
    components: list[Component]
    connections: list[Connection]
    #: signal name -> FMU inputs it drives (signals come from the disturbances, see signals.py)
    inputs: dict[str, list[VarRef]] = field(default_factory=dict)
    #: the Gauss-Seidel order; the controller first gives the sampled-data (ZOH) loop
    order: list[str] | None = None

    def component(self, name: str) -> Component:
        for c in self.components:
            if c.name == name:
                return c
        raise KeyError(name)
