"""What a figure of merit is: a `Metric` (a metrics.json key and its label) computed by a
`MetricGroup` from a case's `CaseData`. The registry is `pvi_cosim.analysis.metrics`."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pvi_cosim.core.results import RunResult
from pvi_cosim.scenario.schema import AnalysisModel


@dataclass(frozen=True)
class Metric:
    key: str  # the metrics.json key
    label: str  # a short column header
    summary: bool = True  # shown in `pvi-cosim run`'s table


@dataclass(frozen=True)
class CaseData:
    """What a metric group may read of one case."""

    result: RunResult
    config: AnalysisModel
    force_time: float | None  # when the first force disturbance starts [s], None without one
    has_base: bool  # the case has base motion
    controller_params: dict[str, Any] | None
    tde_enabled: bool

    @property
    def fs(self) -> float:
        """Sampling rate of the record [Hz]."""
        return 1.0 / float(self.result.time[1] - self.result.time[0])


@dataclass(frozen=True)
class MetricGroup:
    name: str
    metrics: tuple[Metric, ...]
    applies: Callable[[CaseData], bool]
    compute: Callable[[CaseData], dict[str, Any]]


def finite_or_none(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None
