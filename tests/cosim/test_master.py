"""The master against discrete loops whose sequences are computed by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.core.timegrid import step_count
from pvi_cosim.cosim.master import simulate


def loop(fmus: dict[str, Path], gain: float = -10.0, x0: float = 1.0, **plant: float) -> System:
    """ctrl: y = gain*u (computed in doStep); plant: x(t+h) = x + h*u + kick."""
    return System(
        components=[Component("ctrl", fmus["Gain"], {"gain": gain}),
                    Component("plant", fmus["Accumulator"], {"x0": x0, **plant})],
        connections=[Connection(VarRef("plant", "x"), VarRef("ctrl", "u")),
                     Connection(VarRef("ctrl", "y"), VarRef("plant", "u"))],
        inputs={"kick": [VarRef("plant", "kick")]},
        order=["ctrl", "plant"],
    )


def test_sampled_loop_matches_hand_sequence(test_fmus):
    # Gauss-Seidel, controller first: y_k = -10 x_k, x_{k+1} = x_k + 0.01 y_k = 0.9 x_k.
    r = simulate(loop(test_fmus), stop=0.04, step=0.01, signals={"kick": np.zeros(5)},
                 record=["plant.x", "ctrl.y"])
    assert r.ok, r.message
    np.testing.assert_allclose(r.time, [0, 0.01, 0.02, 0.03, 0.04])
    np.testing.assert_allclose(r.columns["plant.x"], [1.0, 0.9, 0.81, 0.729, 0.6561], rtol=1e-12)
    # ctrl.y in row j is the command the plant held over the step that ended at t_j.
    np.testing.assert_allclose(r.columns["ctrl.y"], [0.0, -10.0, -9.0, -8.1, -7.29], rtol=1e-12)


def test_jacobi_loop_matches_hand_sequence(test_fmus):
    # Jacobi: the plant sees the command of the previous step (y_{-1} = 0):
    # x1 = 1 + 0.01*0 = 1, x2 = 1 + 0.01*(-10) = 0.9, x3 = 0.9 + 0.01*(-10) = 0.8, x4 = 0.8 - 0.09 = 0.71.
    r = simulate(loop(test_fmus), stop=0.04, step=0.01, algorithm="jacobi",
                 signals={"kick": np.zeros(5)}, record=["plant.x", "ctrl.y"])
    assert r.ok, r.message
    np.testing.assert_allclose(r.columns["plant.x"], [1.0, 1.0, 0.9, 0.8, 0.71], rtol=1e-12)
    np.testing.assert_allclose(r.columns["ctrl.y"], [0.0, -10.0, -10.0, -9.0, -8.0], rtol=1e-12)


def test_zoh_timing_of_external_signal(test_fmus):
    # A kick of 1 at grid point k=2 is applied over [t_2, t_3]: x jumps between rows 2 and 3 only.
    kick = np.zeros(6)
    kick[2] = 1.0
    r = simulate(loop(test_fmus, gain=0.0, x0=0.0), stop=0.05, step=0.01, signals={"kick": kick},
                 record=["plant.x"])
    np.testing.assert_allclose(r.columns["plant.x"], [0, 0, 0, 1, 1, 1])
    np.testing.assert_allclose(r.columns["kick"], kick)


def test_output_interval_decimates_rows(test_fmus):
    r = simulate(loop(test_fmus), stop=0.04, step=0.01, signals={"kick": np.zeros(5)},
                 record=["plant.x"], output_interval=0.02)
    np.testing.assert_allclose(r.time, [0, 0.02, 0.04])
    np.testing.assert_allclose(r.columns["plant.x"], [1.0, 0.81, 0.6561], rtol=1e-12)


def test_step_size_changes_the_discrete_loop_as_computed(test_fmus):
    # Half the step: x_{k+1} = (1 - 10*0.005) x_k = 0.95 x_k; after 0.04 s, 0.95**8.
    r = simulate(loop(test_fmus), stop=0.04, step=0.005, signals={"kick": np.zeros(9)}, record=["plant.x"])
    assert r.columns["plant.x"][-1] == pytest.approx(0.95**8, rel=1e-12)


@pytest.mark.parametrize("start, stop, step, msg", [
    (0.0, 1.0, 0.3, "does not divide"),
    (0.0, 1.0, 0.0, "positive"),
    (0.0, 1.0, -0.1, "positive"),
    (1.0, 0.5, 0.1, "after start"),
    (0.0, float("nan"), 0.1, "finite"),
])
def test_bad_step_settings(start, stop, step, msg):
    with pytest.raises(BadInput, match=msg):
        step_count(start, stop, step)


def test_output_interval_must_be_multiple(test_fmus):
    with pytest.raises(BadInput, match="record.interval"):
        simulate(loop(test_fmus), stop=0.04, step=0.01, signals={"kick": np.zeros(5)}, output_interval=0.015)


def test_fmu_error_stops_run_keeps_rows_and_log(test_fmus):
    r = simulate(loop(test_fmus, fail_at=0.02), stop=0.05, step=0.01, signals={"kick": np.zeros(6)},
                 record=["plant.x"], fmu_logging={"plant": True})
    assert r.status == "failed"
    assert "plant" in r.message and "0.02" in r.message and "deliberate failure" in r.message
    # Logging is off by default: the message then says how to switch it on.
    off = simulate(loop(test_fmus, fail_at=0.02), stop=0.05, step=0.01, signals={"kick": np.zeros(6)})
    assert "deliberate failure" not in off.message
    assert "FMU logging is off: switch it on with --fmu-log (or `fmu_logging: {plant: on}`" in off.message
    np.testing.assert_allclose(r.columns["plant.x"], [1.0, 0.9, 0.81], rtol=1e-12)
    assert r.failed_at == pytest.approx(0.02)


def test_limits_flag_unstable_run(test_fmus):
    # gain +100 makes x grow by 2x per step: x = 1, 2, 4, 8 ... leaves [-5, 5] at t = 0.03.
    r = simulate(loop(test_fmus, gain=100.0), stop=0.1, step=0.01, signals={"kick": np.zeros(11)},
                 record=["plant.x"], limits={"plant.x": (-5.0, 5.0)})
    assert r.status == "unstable"
    assert "plant.x" in r.message and "0.03" in r.message
    # The row that left the range is kept, so the user sees the offending value.
    np.testing.assert_allclose(r.columns["plant.x"], [1, 2, 4, 8])


def test_unknown_variable_and_wrong_causality(test_fmus):
    s = loop(test_fmus)
    s.connections[0] = Connection(VarRef("plant", "xx"), VarRef("ctrl", "u"))
    with pytest.raises(BadInput, match=r"connections.0.from.*no variable 'xx'.*did you mean x"):
        simulate(s, stop=0.01, step=0.01, signals={"kick": np.zeros(2)})
    s = loop(test_fmus)
    s.connections[0] = Connection(VarRef("plant", "u"), VarRef("ctrl", "u"))
    with pytest.raises(BadInput, match="is a input, not an output"):
        simulate(s, stop=0.01, step=0.01, signals={"kick": np.zeros(2)})


def test_unit_mismatch_is_refused(test_fmus):
    # ctrl.y is in m/s, plant.kick in m.
    s = loop(test_fmus)
    s.inputs = {}
    s.connections.append(Connection(VarRef("ctrl", "y"), VarRef("plant", "kick")))
    with pytest.raises(BadInput, match="unit mismatch.*m/s.*plant.kick in m"):
        simulate(s, stop=0.01, step=0.01)
