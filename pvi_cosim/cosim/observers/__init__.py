"""What the master calls after every macro step (after OSP libcosim's observers): one interface here,
one module per kind — the recorder, the guards that end an unstable run, the interrupt check."""

from __future__ import annotations

from typing import Protocol


class Observer(Protocol):
    """Called once after every macro step with the step index k (the step that ended at t)."""

    def observe(self, k: int, t: float) -> None: ...
