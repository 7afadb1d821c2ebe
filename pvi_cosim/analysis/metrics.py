"""Figures of merit of one finished case: a registry of metric groups, and `case_metrics`.

A group computes one or more metrics.json keys from a case's recorded columns when it applies
(a force disturbance, base motion, an enabled TDC). The summary table, the sweep tables and the
report read the registry's keys and labels, so a new figure of merit is one module with a
`MetricGroup` plus one entry in `_GROUPS` below (docs/architecture.md).
"""

from __future__ import annotations

from typing import Any

from pvi_cosim.analysis.figures import SETTLING, TDE, TRANSMISSIBILITY
from pvi_cosim.analysis.metric import CaseData, Metric, MetricGroup
from pvi_cosim.core.results import RunResult
from pvi_cosim.scenario.schema import AnalysisModel

#: in the order of metrics.json
_GROUPS: list[MetricGroup] = [SETTLING, TRANSMISSIBILITY, TDE]


def register(group: MetricGroup) -> None:
    _GROUPS.append(group)


def metrics() -> list[Metric]:
    """Every registered metric, in the order of metrics.json."""
    return [m for g in _GROUPS for m in g.metrics]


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


