"""The public API re-exported at `pvi_cosim` (docs/cli.md, "Python API") and the registries behind the
extension points (docs/architecture.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import pvi_cosim
from pvi_cosim import engines
from pvi_cosim.analysis import metrics
from pvi_cosim.app import summary, sweep
from pvi_cosim.core.errors import BadInput
from pvi_cosim.signals import disturbances, kinds

ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_example_runs(tmp_path):
    run = pvi_cosim.run_scenario(pvi_cosim.Scenario.load(ROOT / "scenarios" / "hammer.yaml",
                                                         ["experiment.stop=1.5"]),
                                 str(tmp_path), cases=["passive", "tdc"], plots=False, progress=False)
    assert run.status == "ok"
    assert [c.name for c in run.cases] == ["passive", "tdc"]
    # the blow at 1 s: the TDC case settles within the 0.5 s left (docs/findings.md: 0.097 s)
    assert 0.05 < run.cases[1].metrics["settling_time_2pct_s"] < 0.2
    assert (tmp_path / "tdc.csv").is_file() and (tmp_path / "metrics.json").is_file()


def test_public_names_and_version():
    for name in pvi_cosim.__all__:
        assert getattr(pvi_cosim, name) is not None
    assert issubclass(pvi_cosim.BadInput, pvi_cosim.PviCosimError)
    assert pvi_cosim.RunResult.__module__ == "pvi_cosim.core.results"
    assert pvi_cosim.__version__[0].isdigit()
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = pvi_cosim.nope


def test_import_is_cheap():
    """`import pvi_cosim` loads no heavy layer (the names are imported on first use)."""
    code = "import sys, pvi_cosim; print(sorted(m for m in sys.modules if m.startswith('pvi_cosim')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['pvi_cosim']"


def test_engine_registry():
    assert engines.names() == ["ours", "libcosim"]
    assert engines.get("ours").capabilities.watchdog
    assert engines.get("libcosim").capabilities.algorithms == ("jacobi",)
    with pytest.raises(BadInput, match="--engine: 'nope' is not one of ours, libcosim"):
        engines.get("nope")


def test_metric_registry_feeds_the_summary_and_the_sweep():
    keys = [m.key for m in metrics.metrics()]
    assert keys[:2] == ["settling_time_2pct_s", "peak_response"]
    assert "tde_error_ratio" in keys
    assert [k for k, _ in summary.COLUMNS] == [m.key for m in metrics.metrics() if m.summary]
    assert "peak_response" not in dict(summary.COLUMNS)
    assert list(sweep.METRIC_ORDER[: len(keys)]) == keys


def test_disturbance_kind_registry():
    assert kinds.names() == ["hammer", "band_limited", "jumping", "csv", "record", "table"]
    assert kinds.get("hammer").drives == kinds.FORCE
    assert kinds.get("table").drives == kinds.TABLE
    assert kinds.get("csv").path_keys == ("path",)
    assert disturbances.has_force({"b": {"kind": "hammer"}})
    assert not disturbances.has_base_motion({"b": {"kind": "hammer"}})
    assert disturbances.has_base_motion({"g": {"kind": "jumping"}})
    src = disturbances.build_sources({"b": {"kind": "hammer", "amplitude": -200.0, "width": 0.008,
                                            "times": [2.0, 1.0]}}, "s.yaml", ROOT)
    assert disturbances.first_force_time(src) == 1.0
    with pytest.raises(BadInput, match=r"s\.yaml: disturbances\.x\.kind: 'wind' is not one of hammer, "):
        disturbances.build_sources({"x": {"kind": "wind"}}, "s.yaml", ROOT)
