"""What a scenario run tells the user while it works: a header line, a progress bar named after the
case, and one line per case as it ends (status and its key figures). `--quiet` silences all three.

The bar goes to stderr and is cleared when the case ends; the case's line (stdout) takes its place,
so the terminal keeps one readable line per finished case and no half-drawn bar.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from pvi_cosim.analysis.metrics import metrics
from pvi_cosim.core.results import CaseRun

#: Key figures of a case line: the summary table's metrics, with their labels.
SUMMARY = [(m.key, m.label) for m in metrics() if m.summary]


def case_bar(case: str, index: int, count: int) -> Callable[[int, int], None]:
    """A progress(done, total) callback drawing a tqdm bar `case (i/n)`; progress(-1, n) clears it."""
    state: dict[str, Any] = {}

    def update(done: int, total: int) -> None:
        from tqdm import tqdm

        bar = state.get("bar")
        if done < 0:
            if bar is not None:
                bar.close()
            return
        if bar is None:
            # delay: a case shorter than a second draws no bar at all (its line follows at once)
            bar = state["bar"] = tqdm(total=total, desc=f"{case} ({index}/{count})", unit="step", unit_scale=True,
                                      delay=1.0, leave=False, dynamic_ncols=True, file=sys.stderr)
        bar.update(done - bar.n)

    return update


def close_bar(progress: Callable[[int, int], None] | bool) -> None:
    if callable(progress):
        progress(-1, 0)


def _fmt(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def case_line(cr: CaseRun, wall_s: float) -> str:
    """`tdc: ok, settle 2% [s] 0.787, TDE err 0.0975 (2.1 s) -> results/hammer/tdc.csv`."""
    status = cr.result.status + (" (expected)" if cr.expect != "ok" and cr.as_expected else "")
    figures = [f"{label} {_fmt(cr.metrics[key])}" for key, label in SUMMARY if cr.metrics.get(key) is not None]
    where = f" -> {cr.csv}" if cr.csv is not None else ""
    line = ", ".join([f"{cr.name}: {status}", *figures]) + f" ({wall_s:.1f} s){where}"
    if not cr.result.ok and cr.result.message:
        line += f"\n  {cr.result.message}"
    return line


def header_line(scenario: str, cases: list[str], stop: float, out_dir: Any) -> str:
    return (f"scenario {scenario}: {len(cases)} case{'s' if len(cases) != 1 else ''} "
            f"({', '.join(cases)}), {stop:g} s simulated each, results in {out_dir}")
