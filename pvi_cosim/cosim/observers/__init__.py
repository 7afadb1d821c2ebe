"""What the master calls after macro steps (after OSP libcosim's observers): one interface here,
one module per kind — the recorder, the guards that end an unstable run, the interrupt check.

Two shapes of observer are taken: a plain `Observer` (`observe(k, t)` after every step: the
master's own), and an `ExecutionObserver` told of the whole lifecycle of an `Execution`
(`started(execution)`, `stepped(k, t)` after the steps it asks for, `finished(status)`); `every`
(default 1) says after which steps it wants `stepped` — k + 1 a multiple of it. `lifecycle(obs)`
gives either as the second.
"""

from __future__ import annotations

from typing import Any, Protocol


class Observer(Protocol):
    """Called once after every macro step with the step index k (the step that ended at t)."""

    def observe(self, k: int, t: float) -> None: ...


class ExecutionObserver(Protocol):
    """Told when the execution has started (initialized, first row recorded), after step k (ending at
    t) for every k with (k + 1) % every == 0, and when it has finished, with its status."""

    every: int

    def started(self, execution: Any) -> None: ...

    def stepped(self, k: int, t: float) -> None: ...

    def finished(self, status: str) -> None: ...


class _Plain:
    """A plain observer seen as a lifecycle one: `observe` after every step."""

    every = 1

    def __init__(self, obs: Observer) -> None:
        self.stepped = obs.observe

    def started(self, execution: Any) -> None:
        pass

    def finished(self, status: str) -> None:
        pass


class _Filled:
    """A lifecycle observer with the methods or `every` it left out filled in."""

    def __init__(self, obs: Any) -> None:
        self.obs = obs
        every = getattr(obs, "every", 1)
        if not isinstance(every, int) or isinstance(every, bool) or every < 1:
            raise ValueError(f"observer {type(obs).__name__}: every must be a positive integer, got {every!r}")
        self.every = every
        self.stepped = getattr(obs, "stepped", None) or (lambda k, t: None)

    def started(self, execution: Any) -> None:
        if hasattr(self.obs, "started"):
            self.obs.started(execution)

    def finished(self, status: str) -> None:
        if hasattr(self.obs, "finished"):
            self.obs.finished(status)


def lifecycle(obs: Any) -> ExecutionObserver:
    """`obs` as an `ExecutionObserver` (a plain `Observer` is told after every step)."""
    if not any(hasattr(obs, m) for m in ("started", "stepped", "finished")) and hasattr(obs, "observe"):
        return _Plain(obs)  # type: ignore[return-value]
    return _Filled(obs)  # type: ignore[return-value]
