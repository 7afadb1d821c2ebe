"""Multi-rate: a component stepping every n-th base step (`Component.step`), against hand-computed
sequences of a two-rate discrete loop (both algorithms, in the C kernel and in the Python loop), and
the PVI loop with the plant at 0.1 ms and the controller at L = 1 ms."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim.master import simulate
from pvi_cosim.scenario.prepare import case_signals, prepare, routed_signals
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances

ROOT = Path(__file__).resolve().parents[2]


def loop(fmus: dict[str, Path], ctrl_step: float | None = None, plant_step: float | None = None) -> System:
    """ctrl: y = -10 u (computed in doStep); plant: x(t+h) = x + h*u, x0 = 1 (tests/fmus)."""
    return System(
        components=[Component("ctrl", fmus["Gain"], {"gain": -10.0}, ctrl_step),
                    Component("plant", fmus["Accumulator"], {"x0": 1.0}, plant_step)],
        connections=[Connection(VarRef("plant", "x"), VarRef("ctrl", "u")),
                     Connection(VarRef("ctrl", "y"), VarRef("plant", "u"))],
        inputs={"kick": [VarRef("plant", "kick")]},
        order=["ctrl", "plant"],
    )


def run(system: System, kernel: bool, algorithm: str = "sampled", stop: float = 0.06):
    n = round(stop / 0.01)
    r = simulate(system, stop=stop, step=0.01, algorithm=algorithm, signals={"kick": np.zeros(n + 1)},
                 record=["plant.x", "ctrl.y"], kernel=kernel)
    assert r.ok, r.message
    return r


@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "python"])
def test_slow_controller_sampled(test_fmus, kernel):
    # ctrl at 0.02 s (every 2nd base step), plant at 0.01 s, Gauss-Seidel [ctrl, plant]:
    # k=0: ctrl samples x=1, y=-10; x1 = 1 - 0.1 = 0.9.  k=1: y held; x2 = 0.9 - 0.1 = 0.8.
    # k=2: ctrl samples 0.8, y=-8; x3 = 0.72.  k=3: x4 = 0.64.  k=4: y=-6.4; x5 = 0.576.  k=5: x6 = 0.512.
    r = run(loop(test_fmus, ctrl_step=0.02), kernel)
    np.testing.assert_allclose(r.columns["plant.x"], [1, 0.9, 0.8, 0.72, 0.64, 0.576, 0.512], rtol=1e-12)
    np.testing.assert_allclose(r.columns["ctrl.y"], [0, -10, -10, -8, -8, -6.4, -6.4], rtol=1e-12)


@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "python"])
def test_slow_controller_jacobi(test_fmus, kernel):
    # Jacobi: every input from the outputs before anyone steps (y starts at 0).
    # k=0: ctrl reads x=1 -> y=-10; plant reads y=0: x1 = 1.   k=1: plant reads -10: x2 = 0.9.
    # k=2: ctrl reads 0.9 -> -9; plant reads -10: x3 = 0.8.   k=3: plant reads -9: x4 = 0.71.
    # k=4: ctrl reads 0.71 -> -7.1; plant reads -9: x5 = 0.62.  k=5: plant reads -7.1: x6 = 0.549.
    r = run(loop(test_fmus, ctrl_step=0.02), kernel, "jacobi")
    np.testing.assert_allclose(r.columns["plant.x"], [1, 1, 0.9, 0.8, 0.71, 0.62, 0.549], rtol=1e-12)
    np.testing.assert_allclose(r.columns["ctrl.y"], [0, -10, -10, -9, -9, -7.1, -7.1], rtol=1e-12)


@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "python"])
def test_slow_plant_publishes_after_its_step(test_fmus, kernel):
    # plant at 0.02 s, ctrl at 0.01 s: a unit's outputs are read right after its step (as at one rate)
    # and held to its next instant. k=0: y=-10, plant steps 0.02 s: x = 1 - 0.2 = 0.8.  k=1: ctrl
    # reads 0.8, y=-8; plant idle.  k=2: y=-8, x = 0.8 - 0.16 = 0.64.  k=3: y=-6.4, plant idle.
    r = run(loop(test_fmus, plant_step=0.02), kernel, stop=0.04)
    np.testing.assert_allclose(r.columns["plant.x"], [1, 0.8, 0.8, 0.64, 0.64], rtol=1e-12)
    np.testing.assert_allclose(r.columns["ctrl.y"], [0, -10, -8, -8, -6.4], rtol=1e-12)


def test_kernel_and_python_loop_give_the_same_bytes(test_fmus):
    for algorithm in ("sampled", "jacobi"):
        a = run(loop(test_fmus, ctrl_step=0.03), True, algorithm, stop=0.6)
        b = run(loop(test_fmus, ctrl_step=0.03), False, algorithm, stop=0.6)
        for name in a.columns:
            assert a.columns[name].tobytes() == b.columns[name].tobytes(), (algorithm, name)


@pytest.mark.parametrize("step, msg", [
    (0.015, "0.015 s is not a whole multiple of experiment.step"),
    (0.04, "0.04 s does not divide the run"),
    (-0.02, "must be a positive number"),
])
def test_bad_rates_are_refused(test_fmus, step, msg):
    with pytest.raises(BadInput, match=f"components.ctrl.step: {msg}"):
        simulate(loop(test_fmus, ctrl_step=step), stop=0.06, step=0.01, signals={"kick": np.zeros(7)})


def _hammer(sets: list[str], held_from: dict[str, np.ndarray] | None = None
            ) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The hammer scenario's tdc case, 0.4 s with a blow at 0.1 s; (time, columns, signals). With
    `held_from` (the signals of a 1 ms run) each 1 ms sample is held over the finer grid's steps."""
    sc = Scenario.load(ROOT / "scenarios" / "hammer.yaml", ["experiment.stop=0.4", "disturbances.blow.times=[0.1]",
                                                           *sets])
    m = sc.model
    system = prepare(sc, ["tdc"])["tdc"]
    sources = disturbances.build_sources(m.disturbances, sc.where, sc.path.parent)
    routed = routed_signals(sc, system, sources, case_signals(sc, sources))
    sigs = {k: np.asarray(v, dtype=float) for k, v in routed.items()}
    if held_from is not None:
        n = round(1e-3 / m.experiment.step)
        sigs = {k: held_from[k][np.arange(len(v)) // n] for k, v in sigs.items()}
    r = simulate(system, start=m.experiment.start, stop=m.experiment.stop, step=m.experiment.step,
                 signals=sigs, record=list(m.record.variables), limits=dict(m.limits))
    assert r.ok, r.message
    return r.time, r.columns, sigs


def test_pvi_plant_at_a_tenth_of_a_millisecond_controller_at_one():
    """The plant at 0.1 ms with the controller at 1 ms is still the paper's sampled-data loop at
    L = 1 ms: the same bytes as the controller FMU's own 1 ms sample clock (`sample_period`) at the
    0.1 ms step, the command held over each millisecond, and — fed the 1 ms run's signals held over
    each millisecond — the 1 ms run itself at its rows."""
    fine = ["experiment.step=0.0001"]
    t, multi, _ = _hammer([*fine, "components.controller.step=0.001"])
    _, clocked, _ = _hammer([*fine, "components.controller.parameters.sample_period=0.001"])
    for name in multi:
        assert multi[name].tobytes() == clocked[name].tobytes(), name
    v = multi["controller.V_valve"]
    changes = np.flatnonzero(np.diff(v) != 0) + 1  # rows where the command changed
    assert changes.size > 50  # the blow at 0.1 s makes the controller act
    assert np.all(changes % 10 == 1)  # only after a controller step at t = 1 ms * m (row 10 m + 1)
    # The rig's sensor chain (noise drawn and filters run per doStep) depends on the plant's step by
    # design; without it, and with the levelling loop at 1 ms too, nothing else does.
    ideal = [f"components.plant.parameters.{p}=0.0" for p in ("sensor_noise_psd", "sensor_hp_hz", "adc_noise_rms")]
    t1, coarse, coarse_sigs = _hammer(ideal)
    _, held, _ = _hammer([*ideal, *fine, "components.controller.step=0.001", "components.levelling.step=0.001"],
                         held_from=coarse_sigs)
    np.testing.assert_allclose(t[::10], t1, rtol=0, atol=1e-12)
    # Measured: max |diff| / max |value| 6.2e-15 (a_p), 4.9e-14 (x_p), 7.7e-15 (V_valve): rounding of
    # the plant's 0.1 ms substeps taken in one doStep of 1 ms against ten doSteps of 0.1 ms.
    for name in ("plant.a_p", "plant.x_p", "controller.V_valve"):
        a, b = held[name][::10], coarse[name]
        assert np.max(np.abs(a - b)) / np.max(np.abs(b)) < 1e-12, name


def test_execution_steps_a_two_rate_loop_by_hand(test_fmus):
    from pvi_cosim import Execution, RunOptions

    opts = RunOptions(stop=0.06, step=0.01, record=["plant.x"])
    with Execution(options=replace(opts)) as ex:
        ex.add_unit("ctrl", test_fmus["Gain"], {"gain": -10.0}, step=0.02)
        ex.add_unit("plant", test_fmus["Accumulator"], {"x0": 1.0})
        ex.connect("plant.x", "ctrl.u")
        ex.connect("ctrl.y", "plant.u")
        ex.add_signal("kick", np.zeros(7), ["plant.kick"])
        ex.initialize()
        assert ex.k == 0 and ex.value("plant.x") == 1.0
        assert ex.step() and ex.value("plant.x") == pytest.approx(0.9) and ex.value("ctrl.y") == -10.0
        assert ex.simulate_until(0.03) and ex.k == 3 and ex.value("plant.x") == pytest.approx(0.72)
        ex.stop()
        assert not ex.step() and ex.status == "finished_early"
        r = ex.result()
    np.testing.assert_allclose(r.columns["plant.x"], [1, 0.9, 0.8, 0.72], rtol=1e-12)
    assert r.ok and r.status == "finished_early" and "Execution.stop" in (r.message or "")
