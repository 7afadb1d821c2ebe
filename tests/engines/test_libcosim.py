"""The libcosim engine (OSP libcosim, a second master) against our master in Jacobi mode."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim.master import simulate
from pvi_cosim.cosim.options import RunOptions
from pvi_cosim.engines import simulate_with
from pvi_cosim.engines.libcosim import simulate_libcosim
from pvi_cosim.scenario.prepare import prepare, signal_grid
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances

ROOT = Path(__file__).resolve().parents[2]


def _hammer(stop: float, name: str = "hammer") -> tuple[Scenario, dict[str, System], dict[str, np.ndarray]]:
    sc = Scenario.load(ROOT / "scenarios" / f"{name}.yaml", [f"experiment.stop={stop}", "experiment.algorithm=jacobi"])
    m = sc.model
    sources = disturbances.build_sources(m.disturbances, sc.where, sc.path.parent)
    return sc, prepare(sc), disturbances.evaluate(sources, signal_grid(sc), sc.where)


@pytest.mark.parametrize("case", ["passive", "tdc"])
def test_hammer_equals_our_jacobi_master(case: str, passive_hammer) -> None:  # noqa: ANN001
    sc, systems, sigs = _hammer(2.0)
    m = sc.model
    kw = dict(stop=2.0, step=m.experiment.step, algorithm="jacobi", signals=sigs, record=list(m.record.variables),
              output_interval=m.record.interval, limits=dict(m.limits))
    ours = simulate(systems[case], **kw)
    peer = simulate_libcosim(systems[case], RunOptions(**kw))
    assert ours.ok and peer.ok, (ours.message, peer.message)
    np.testing.assert_array_equal(ours.time, peer.time)
    assert set(ours.columns) == set(peer.columns)
    for name, x in ours.columns.items():
        y = peer.columns[name]
        # libcosim passes h as a difference of double time points (ulp jitter), so agreement is to
        # rounding, not bit-exact: measured max |diff| / max |x| about 1e-13 over 2 s.
        assert np.max(np.abs(x - y)) <= 1e-10 * max(1.0, float(np.max(np.abs(x)))), name
    # The blow must be in the compared window, or equality would be trivial.
    assert np.max(np.abs(ours.columns["plant.a_p"])) > 1.0
    if case == "passive":  # the chain's anchor: libcosim's run is the exact passive response
        passive_hammer(peer.time, peer.columns["plant.x_p"], peer.columns["plant.v_p"])


@pytest.mark.parametrize("name", ["hammer_native", "hammer_native_full"])
def test_native_fmus_under_libcosim(name: str) -> None:
    """The native C FMUs (FMI 2.0; the full plant model in hammer_native_full) in OSP libcosim, against our master."""
    sc, systems, sigs = _hammer(1.5, name)
    m = sc.model
    kw = dict(stop=1.5, step=m.experiment.step, algorithm="jacobi", signals=sigs, record=list(m.record.variables),
              output_interval=m.record.interval, limits=dict(m.limits))
    ours, peer = simulate(systems["tdc"], **kw), simulate_libcosim(systems["tdc"], RunOptions(**kw))
    assert ours.ok and peer.ok, (ours.message, peer.message)
    for col, x in ours.columns.items():
        # as above: h from a difference of time points, agreement to rounding
        assert np.max(np.abs(x - peer.columns[col])) <= 1e-10 * max(1.0, float(np.max(np.abs(x)))), col
    assert np.max(np.abs(ours.columns["plant.acc_payload"])) > 1.0


def test_discrete_loop_matches_hand_sequence(test_fmus: dict[str, Path]) -> None:
    # Jacobi: x_{k+1} = x_k + h y_{k-1} + kick_k with y_k = -10 x_k (see tests/test_master.py).
    system = System(
        components=[Component("ctrl", test_fmus["Gain"], {"gain": -10.0}),
                    Component("plant", test_fmus["Accumulator"], {"x0": 1.0})],
        connections=[Connection(VarRef("plant", "x"), VarRef("ctrl", "u")),
                     Connection(VarRef("ctrl", "y"), VarRef("plant", "u"))],
        inputs={"kick": [VarRef("plant", "kick")]})
    kick = np.array([0.0, 0.5, 0.0, 0.0, 0.0])
    r = simulate_with("libcosim", system, RunOptions(stop=0.04, step=0.01, signals={"kick": kick},
                                                     record=["plant.x"], algorithm="jacobi"))
    ours = simulate(system, stop=0.04, step=0.01, signals={"kick": kick}, record=["plant.x"], algorithm="jacobi")
    assert r.ok, r.message
    # x1 = 1, x2 = 1 - 0.1 + 0.5 = 1.4 (kick_1 held over [t_1, t_2]), x3 = 1.4 - 0.1 = 1.3, x4 = 1.3 - 0.14
    np.testing.assert_allclose(r.columns["plant.x"], [1.0, 1.0, 1.4, 1.3, 1.16], rtol=1e-12)
    np.testing.assert_allclose(r.columns["plant.x"], ours.columns["plant.x"], rtol=1e-12)
    np.testing.assert_array_equal(r.columns["kick"], kick)


def test_unstable_and_failed_runs_are_reported(test_fmus: dict[str, Path]) -> None:
    system = System(
        components=[Component("ctrl", test_fmus["Gain"], {"gain": 10.0}),
                    Component("plant", test_fmus["Accumulator"], {"x0": 1.0})],
        connections=[Connection(VarRef("plant", "x"), VarRef("ctrl", "u")),
                     Connection(VarRef("ctrl", "y"), VarRef("plant", "u"))])
    r = simulate_libcosim(system, RunOptions(stop=1.0, step=0.01, record=["plant.x"], limits={"plant.x": (-5.0, 5.0)},
                                             algorithm="jacobi"))
    ours = simulate(system, stop=1.0, step=0.01, record=["plant.x"], limits={"plant.x": (-5.0, 5.0)},
                    algorithm="jacobi")
    assert r.status == ours.status == "unstable"
    assert "plant.x" in r.message
    assert r.failed_at == pytest.approx(ours.failed_at)
    np.testing.assert_allclose(r.columns["plant.x"], ours.columns["plant.x"], rtol=1e-12)
    system.components[1].parameters["fail_at"] = 0.05
    r = simulate_libcosim(system, RunOptions(stop=1.0, step=0.01, record=["plant.x"], algorithm="jacobi"))
    assert r.status == "failed" and r.failed_at == pytest.approx(0.05)
    assert len(r.time) == 6


def test_sampled_algorithm_is_refused(test_fmus: dict[str, Path]) -> None:
    system = System(components=[Component("plant", test_fmus["Accumulator"], {})], connections=[])
    with pytest.raises(BadInput, match="Jacobi"):
        simulate_libcosim(system, RunOptions(stop=0.1, step=0.01, algorithm="sampled"))
    system.components[0].step = 0.02
    with pytest.raises(BadInput, match="components.plant.step: --engine libcosim steps every component"):
        simulate_libcosim(system, RunOptions(stop=0.1, step=0.01, algorithm="jacobi"))
    with pytest.raises(BadInput, match="engine"):
        simulate_with("openmodelica", system, RunOptions(stop=0.1, step=0.01))


def test_cli_engine_libcosim(tmp_path: Path, passive_hammer) -> None:  # noqa: ANN001
    from pvi_cosim.app.cli import main
    from pvi_cosim.io.atomic import read_csv

    # Past the blow at 1 s (the disturbance inputs must reach libcosim's plant), both cases.
    args = ["run", str(ROOT / "scenarios" / "hammer.yaml"), "--quiet", "--no-plots", "--case", "tdc",
            "--case", "passive", "--set", "experiment.stop=1.1", "--out", str(tmp_path)]
    assert main([*args, "--engine", "libcosim"]) == 2  # sampled is not libcosim's algorithm
    assert main([*args, "--engine", "libcosim", "--set", "experiment.algorithm=jacobi"]) == 0
    peer, passive = read_csv(tmp_path / "tdc.csv"), read_csv(tmp_path / "passive.csv")
    passive_hammer(passive["time"], passive["plant.x_p"], passive["plant.v_p"])
    assert main([*args, "--set", "experiment.algorithm=jacobi"]) == 0
    ours = read_csv(tmp_path / "tdc.csv")
    assert len(peer["time"]) == 1101 and np.max(np.abs(peer["plant.a_p"])) > 1.0
    for name, x in ours.items():
        assert np.max(np.abs(x - peer[name])) <= 1e-10 * max(1.0, float(np.max(np.abs(x)))), name


def test_model_exchange_component_is_refused() -> None:
    # Before: libcosim was handed the FMU as it is and failed inside on a missing co-simulation part.
    from pvi_cosim.toolchain.native import build_native

    plant = build_native()["NativePviPlant"]  # both interfaces in one FMU
    system = System(components=[Component("plant", plant, {}, interface="model-exchange")], connections=[])
    with pytest.raises(BadInput, match="components.plant.interface: --engine libcosim runs co-simulation FMUs"):
        simulate_libcosim(system, RunOptions(stop=0.1, step=0.01, algorithm="jacobi"))
