"""What runs produce: one system run (`RunResult`), one scenario case (`CaseRun`), a scenario (`ScenarioRun`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core.errors import PviCosimError


@dataclass
class RunResult:
    """What a run produced. `columns` maps "component.variable" (or a signal name) to its samples."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    #: "ok", "finished_early" (a unit ended the simulation as the standard allows: not a failure,
    #: `message` says who and when), "failed", "unstable", "interrupted"
    status: str = "ok"
    message: str | None = None
    error: PviCosimError | None = None
    failed_at: float | None = None
    wall_time_s: float = 0.0
    steps: int = 0
    log: dict[str, list[str]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True for a run that ended without a failure: at the stop time, or finished early."""
        return self.status in ("ok", "finished_early")


@dataclass
class CaseRun:
    name: str
    result: RunResult
    metrics: dict[str, Any]
    csv: Path | None = None
    expect: str = "ok"  # the scenario's `expect` for the case: "unstable" demonstrates an instability

    @property
    def as_expected(self) -> bool:
        return self.result.status == self.expect or (self.result.ok and self.expect == "ok")


@dataclass
class ScenarioRun:
    scenario: str
    out_dir: Path
    cases: list[CaseRun] = field(default_factory=list)
    #: a signal ended the run (during a case, or between cases: then every written case is whole)
    interrupted: bool = False

    @property
    def status(self) -> str:
        """"ok" when every case ended as its scenario expects (an `expect: unstable` case that went
        unstable is ok); else the first unexpected status ("interrupted" always counts;
        "unexpected" for an `expect: unstable` case that ran to the end)."""
        for c in self.cases:
            if c.result.status == "interrupted" or not c.as_expected:
                return "unexpected" if c.result.ok else c.result.status
        return "interrupted" if self.interrupted else "ok"

    def metrics_doc(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "cases": {c.name: c.metrics for c in self.cases}}
