"""The short table `pvi-cosim run` prints after a scenario."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pvi_cosim.analysis.metrics import metrics

if TYPE_CHECKING:
    from pvi_cosim.core.results import ScenarioRun

COLUMNS = [(m.key, m.label) for m in metrics() if m.summary]


def _fmt(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def print_summary(run: ScenarioRun) -> None:
    cols = [(k, h) for k, h in COLUMNS if any(k in c.metrics for c in run.cases)]
    header = ["case", "status", *[h for _, h in cols]]
    rows = [[c.name, c.result.status + (" (expected)" if c.expect != "ok" and c.as_expected else ""),
             *[_fmt(c.metrics.get(k)) for k, _ in cols]] for c in run.cases]
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    print(f"scenario {run.scenario}: results in {run.out_dir}")
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for r in rows:
        print("  ".join(str(x).ljust(w) for x, w in zip(r, widths, strict=True)))
    for c in run.cases:
        if c.result.message:
            print(f"{c.name}: {c.result.message}")
