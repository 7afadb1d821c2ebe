"""Co-simulation algorithms as objects: how one base step of the grid is taken.

An algorithm turns the units (in `experiment.order`) into a *schedule*: the actions of one base
step, in order, each `(op, unit index)` with `op` one of `INPUTS` (copy the connections into the
unit's inputs and write its signal samples), `STEP` (set its inputs, doStep) and `OUTPUTS` (read
its outputs). The schedule is computed once per run and executed as it is by all three executors:
the Real-only Python loop (`loop.py`), the typed loop (`typed_loop.py`) and the C kernel
(`kernel/step_kernel.c`, which receives it as an array), so the algorithms are written here once.

Multi-rate is the same schedule with a rate per unit: a unit whose communication step is `n` base
steps (`components.<name>.step`) acts only at base steps k with k % n == 0, and then steps over
n base steps. Between its instants it is skipped in every action: its inputs are not written (they
are sampled at its own instants), its outputs are not read (the others see them held since its
last instant). Within an instant the order of the actions is the algorithm's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

INPUTS, STEP, OUTPUTS = 0, 1, 2

#: (op, unit index): one action of a base step
Action = tuple[int, int]


class Algorithm(Protocol):
    """How a base step is taken: `schedule(n)` gives the actions for n units (in the run's order)."""

    name: str

    def schedule(self, n_units: int) -> list[Action]: ...


@dataclass(frozen=True)
class GaussSeidel:
    """`sampled`: each unit in turn sets its inputs from what the units before it in the order have
    just produced, steps and publishes its outputs. With [controller, plant] this is the
    sampled-data loop: sample, compute, hold the command over the step, no computation delay."""

    name: ClassVar[str] = "sampled"

    def schedule(self, n_units: int) -> list[Action]:
        return [(op, i) for i in range(n_units) for op in (INPUTS, STEP, OUTPUTS)]


@dataclass(frozen=True)
class Jacobi:
    """`jacobi`: every unit's inputs come from the outputs at t_k, before any unit steps; then all
    step, then all publish. A command computed at t_k reaches the plant one step later."""

    name: ClassVar[str] = "jacobi"

    def schedule(self, n_units: int) -> list[Action]:
        return [(op, i) for op in (INPUTS, STEP, OUTPUTS) for i in range(n_units)]


ALGORITHMS: dict[str, Algorithm] = {a.name: a for a in (GaussSeidel(), Jacobi())}


def get(name: str) -> Algorithm:
    """The algorithm called `name` (validate refuses unknown names before a run starts)."""
    return ALGORITHMS[name]


def stages(schedule: list[Action]) -> list[tuple[int, list[int]]]:
    """The schedule with consecutive actions of the same op merged: [(op, [unit, ...]), ...] (what
    the Python loops iterate over)."""
    out: list[tuple[int, list[int]]] = []
    for op, i in schedule:
        if out and out[-1][0] == op:
            out[-1][1].append(i)
        else:
            out.append((op, [i]))
    return out
