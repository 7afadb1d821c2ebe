"""The run-memory estimate against what a ground-motion run was measured to allocate (core/limits.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pvi_cosim.core import limits
from pvi_cosim.core.errors import BadInput
from pvi_cosim.scenario.prepare import prepare
from pvi_cosim.scenario.schema import Scenario

SEISMIC = Path(__file__).resolve().parents[2] / "scenarios" / "seismic.yaml"


def test_seismic_45000_s_is_refused_before_it_allocates():
    # Measured: this run peaked at 5 GB while the old estimate (6 doubles per step) said 3.3 GB.
    sc = Scenario.load(SEISMIC, ["experiment.stop=45000", "record.interval=0.01"])
    with pytest.raises(BadInput, match=r"record: the run would need about 5\.\d GiB"):
        prepare(sc, ["tdc"])


def test_the_estimate_covers_the_measured_growth_per_step():
    # seismic tdc, 1 ms record: 343 B per step measured (11 recorded + 4 signal columns).
    per_step = limits.run_bytes(1_000_000, 1, 15, True) / 1_000_000
    assert 343 <= per_step <= 1.2 * 343
    # 10 ms record: 123 B per step measured
    per_step = limits.run_bytes(1_000_000, 10, 15, True) / 1_000_000
    assert 123 <= per_step <= 1.2 * 123
