"""Sustained actuator saturation: a loop that holds its valve at the limit is not controlling.

An unstable TDC (M̄' beyond either end of the sampled loop's range) does not always blow up: the
±10 V valve limit can hold it in a bounded limit cycle (a ~17 Hz oscillation below the range, a
~235 Hz chatter above it) whose payload acceleration stays small, so neither the finite guard nor
the `limits` ranges notice it. The scenario key `saturation` names actuator outputs with their
limit, the largest share of a sliding window they may sit at it, and the window; a run that
exceeds it is reclassified `unstable` with the time the window ended. The check runs on the
recorded column after the run (the runner records the watched variables), so it costs the step
loop nothing and every row is kept.
"""

from __future__ import annotations

import numpy as np

from pvi_cosim.core.results import RunResult
from pvi_cosim.scenario.schema import SaturationModel


def first_violation(t: np.ndarray, x: np.ndarray, spec: SaturationModel) -> tuple[float, float] | None:
    """(end time of the first window with too large a saturated share, that share), or None."""
    if len(t) < 2:
        return None
    dt = float(t[1] - t[0])
    n = max(1, int(round(spec.window / dt)))
    if len(x) < n:
        return None
    at = (np.abs(x) >= spec.limit * (1.0 - 1e-9)).astype(np.int64)
    cs = np.concatenate(([0], np.cumsum(at)))
    share = (cs[n:] - cs[:-n]) / n  # share[i]: samples i .. i+n-1
    bad = np.flatnonzero(share > spec.max_fraction)
    if bad.size == 0:
        return None
    i = int(bad[0])
    return float(t[i + n - 1]), float(share[i])


def check(result: RunResult, saturation: dict[str, SaturationModel]) -> RunResult:
    """Reclassify an `ok` result as `unstable` when a watched actuator saturates for too long."""
    if not result.ok:
        return result
    for name, spec in saturation.items():
        x = result.columns.get(name)
        if x is None:
            continue
        hit = first_violation(result.time, np.asarray(x, dtype=float), spec)
        if hit is not None:
            t_end, share = hit
            result.status = "unstable"
            result.failed_at = t_end
            result.message = (f"unstable run: {name} sat at its ±{spec.limit:g} limit for {100 * share:.0f} % of "
                              f"the {spec.window:g} s ending at t = {t_end:.6g} s (saturation.{name}: at most "
                              f"{100 * spec.max_fraction:.0f} %): a limit cycle held by the actuator, not control")
            return result
    return result
