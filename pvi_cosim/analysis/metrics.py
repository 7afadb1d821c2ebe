"""Figures of merit of one finished case: a registry of metric groups, and `case_metrics`.

A group computes one or more metrics.json keys from a case's recorded columns when it applies
(a force disturbance, base motion, an enabled TDC). The summary table, the sweep tables and the
report read the registry's keys and labels, so a new figure of merit is one module with a
`MetricGroup` plus one `register(...)` line (docs/architecture.md).
"""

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


_GROUPS: list[MetricGroup] = []


def register(group: MetricGroup) -> None:
    _GROUPS.append(group)


def metrics() -> list[Metric]:
    """Every registered metric, in the order of metrics.json."""
    return [m for g in _GROUPS for m in g.metrics]


def finite_or_none(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def case_metrics(result: RunResult, analysis_cfg: AnalysisModel, *, force_time: float | None,
                 has_base: bool, controller_params: dict[str, Any] | None,
                 tde_enabled: bool) -> dict[str, Any]:
    """Metrics of one case: settling time with a force disturbance, transmissibility with base
    motion, the TDE error ratio when a TDC controller ran. Non-computable values are None."""
    out: dict[str, Any] = {"status": result.status}
    if len(result.time) < 2:
        return out
    data = CaseData(result, analysis_cfg, force_time, has_base, controller_params, tde_enabled)
    for group in _GROUPS:
        if group.applies(data):
            out.update(group.compute(data))
    return out


def _register_builtins() -> None:
    from pvi_cosim.analysis.figures import SETTLING, TDE, TRANSMISSIBILITY

    for group in (SETTLING, TRANSMISSIBILITY, TDE):
        register(group)


_register_builtins()
