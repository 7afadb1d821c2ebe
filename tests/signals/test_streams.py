"""Signals evaluated on demand (pvi_cosim/streams.py): the same samples as on the whole grid, less memory."""

from __future__ import annotations

import random
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.cosim import kernel
from pvi_cosim.cosim.master import simulate
from pvi_cosim.scenario.prepare import case_signals, prepare, signal_grid
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances, streams
from pvi_cosim.signals import sources as signals
from pvi_cosim.toolchain import native

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def test_grid_step_is_numpys_mean_of_the_differences():
    rng = random.Random(7)
    grids = [(0.0, 1e-3, n) for n in (*range(1, 300), 1000, 4211, 8000, 10000, 260000)]
    grids += [(rng.choice([0.0, 0.5, rng.uniform(-100, 100)]), rng.choice([1e-3, 3e-3, 0.01, rng.uniform(1e-5, 0.1)]),
               rng.choice([rng.randint(1, 300), rng.randint(1, 5000), rng.randint(1, 100000)])) for _ in range(200)]
    differ = 0
    for start, step, n in grids:
        t = start + np.arange(n + 1) * step
        expected = signals._grid_step(t) if n >= 1 else None
        assert streams.grid_step(start, step, n) == expected, (start, step, n)
        differ += expected != step
    assert differ > 10  # the mean is often not the step itself, so the emulation matters


@pytest.mark.parametrize("hammers, start, step, n", [
    ([signals.Hammer(-200.0, 0.008, [1.0])], 0.0, 1e-3, 8001),
    ([signals.Hammer(-200.0, 0.008, [0.0, 0.0105, 2.0004, 7.999, 9.0])], 0.0, 1e-3, 8001),  # edges, outside
    ([signals.Hammer(50.0, 0.0033, [0.25, 0.2512]), signals.Hammer(-7.0, 0.02, [0.251], hold="sample")],
     0.5, 3e-3, 4211),  # overlapping pulses of two sources, a grid whose mean step is not the step
    ([signals.Hammer(1.0, 0.5, [3.0, 3.2])], 2.0, 0.01, 2657),
])
def test_hammer_force_windows_equal_the_whole_grid(hammers, start, step, n):
    t = start + np.arange(n) * step
    whole = signals.evaluate_force(hammers, t)
    stream = streams.hammer_force(hammers, start, step, n)
    assert stream is not None and len(stream) == n
    assert np.asarray(stream).tobytes() == whole.tobytes()
    assert sum(len(v) for _, v in stream.windows) < n / 4  # only around the blows
    for k0, k1 in ((0, 1000), (990, 2011), (n - 7, n), (5, 5)):
        assert stream.chunk(k0, k1).tobytes() == whole[k0:k1].tobytes()
    idx = np.arange(0, n, 3)
    assert stream.take(idx).tobytes() == whole[idx].tobytes()


def test_constant_stream():
    c = streams.Constant(10, 0.0)
    assert c.constant == 0.0 and len(c) == 10
    assert np.asarray(c).tobytes() == np.zeros(10).tobytes()
    assert c.chunk(8, 12).tolist() == [0.0, 0.0] and c.take(np.array([1, 9])).tolist() == [0.0, 0.0]


@pytest.mark.parametrize("name", ["hammer.yaml", "seismic.yaml", "combined.yaml", "hammer_native.yaml"])
def test_scenario_streams_equal_the_whole_grid_signals(name):
    sc = Scenario.load(SCENARIOS / name, ["experiment.stop=30.0"])
    sources = disturbances.build_sources(sc.model.disturbances, sc.where, sc.path.parent)
    whole = disturbances.evaluate(sources, signal_grid(sc), sc.where)
    lazy = case_signals(sc, sources)
    assert list(lazy) == list(whole)
    for key in whole:
        assert np.asarray(lazy[key]).tobytes() == whole[key].tobytes(), key
    if name.startswith("hammer"):  # no ground motion: nothing over the whole grid at all
        assert all(isinstance(v, streams.Stream) for v in lazy.values())
        assert lazy["base_velocity"].constant == 0.0


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_non_finite_hammer_is_refused_as_before():
    sources = {"blow": signals.Hammer(1e308, 1e10, [0.5])}  # amplitude / (pi / width) overflows
    with pytest.raises(Exception, match="force signal is not finite") as lazy:
        disturbances.evaluate_streams(sources, 0.0, 1e-3, 1000, "x.yaml")
    with pytest.raises(Exception, match="force signal is not finite") as whole:
        disturbances.evaluate(sources, np.arange(1001) * 1e-3, "x.yaml")
    assert str(lazy.value) == str(whole.value)


@pytest.mark.skipif(native.compiler() is None or kernel.library() is None, reason="needs gcc")
def test_memory_does_not_grow_with_the_length_for_a_fixed_record():
    # hammer with the native FMUs, 10 vs 200 s, 201 rows either way: numpy allocations (traced)
    native.build_native()
    peaks = []
    for stop in (10.0, 200.0):
        interval = stop / 200
        sc = Scenario.load(SCENARIOS / "hammer_native.yaml", [f"experiment.stop={stop}",
                                                              f"record.interval={interval!r}"])
        system = prepare(sc, ["passive"])["passive"]
        m = sc.model
        tracemalloc.start()
        sources = disturbances.build_sources(m.disturbances, sc.where, sc.path.parent)
        sigs = case_signals(sc, sources)
        r = simulate(system, start=m.experiment.start, stop=m.experiment.stop, step=m.experiment.step,
                     algorithm=m.experiment.algorithm, signals=sigs, record=list(m.record.variables),
                     output_interval=m.record.interval, limits=dict(m.limits))
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert r.ok and len(r.time) == 201, r.message
    # 190 000 more steps: whole-grid signals would take 5 x 8 B per step = 7.6 MB more
    assert peaks[1] - peaks[0] < 0.5e6, peaks
