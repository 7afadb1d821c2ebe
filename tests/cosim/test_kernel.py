"""The master's C stepping kernel (pvi_cosim/kernel) against its Python loop: the same runs, bit for bit.

Every comparison runs one system twice, `simulate(..., kernel=True)` and `kernel=False`, and
requires the same bytes in every column, the same status, message, failure time, step count and
FMU logs; a spy makes sure the first run really went through the kernel.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim import kernel, manipulators
from pvi_cosim.cosim.master import simulate
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.scenario.prepare import case_signals, prepare, signal_grid
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances
from pvi_cosim.toolchain import native

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"

# No compiler is a skip (CI installs gcc, so CI fails on it); a compiler that fails on our
# step_kernel.c is a failure of every test here (the `kernel_built` fixture), never a skip.
pytestmark = [pytest.mark.skipif(native.compiler() is None or not kernel.enabled(),
                                 reason="no C compiler for the step kernel, or PVI_COSIM_KERNEL=0"),
              pytest.mark.usefixtures("kernel_built")]


@pytest.fixture
def kernel_runs(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the runs that went through the kernel."""
    runs: list[int] = []
    real = kernel.KernelLoop

    def spy(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        runs.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(kernel, "KernelLoop", spy)
    return runs


def assert_same(a: RunResult, b: RunResult) -> None:
    assert (a.status, a.message, a.failed_at, a.steps) == (b.status, b.message, b.failed_at, b.steps)
    assert type(a.error) is type(b.error)
    assert a.time.tobytes() == b.time.tobytes()
    assert list(a.columns) == list(b.columns)
    for name in a.columns:
        assert a.columns[name].dtype == b.columns[name].dtype, name
        assert a.columns[name].tobytes() == b.columns[name].tobytes(), name
    assert a.log == b.log


def both(runs: list[int], system: System, **kwargs: object) -> tuple[RunResult, RunResult]:
    before = len(runs)
    with_kernel = simulate(system, kernel=True, **kwargs)
    assert len(runs) == before + 1, "the run did not go through the kernel"
    python = simulate(system, kernel=False, **kwargs)
    assert len(runs) == before + 1, "kernel=False went through the kernel"
    assert_same(with_kernel, python)
    return with_kernel, python


def loop(fmus: dict[str, Path], gain: float = -10.0, **plant: float) -> System:
    return System(
        components=[Component("ctrl", fmus["Gain"], {"gain": gain}),
                    Component("plant", fmus["Accumulator"], {"x0": 1.0, **plant})],
        connections=[Connection(VarRef("plant", "x"), VarRef("ctrl", "u")),
                     Connection(VarRef("ctrl", "y"), VarRef("plant", "u"))],
        inputs={"kick": [VarRef("plant", "kick")]},
        order=["ctrl", "plant"],
    )


@pytest.mark.parametrize("algorithm", ["sampled", "jacobi"])
@pytest.mark.parametrize("interval", [None, 0.03])
def test_test_fmus_loop(test_fmus, kernel_runs, algorithm, interval):
    kick = np.sin(np.arange(2501) * 0.37)  # 2500 steps: several chunks, a record stride of 3
    r, _ = both(kernel_runs, loop(test_fmus), stop=25.0, step=0.01, algorithm=algorithm, signals={"kick": kick},
                record=["plant.x", "ctrl.y"], output_interval=interval)
    assert r.ok and len(r.time) == (2501 if interval is None else 834)
    # the hand recurrence (test_master.py): x_{k+1} = x_k + h u + kick_k, u = y_k (sampled) or y_{k-1}
    x, y_prev, hand = 1.0, 0.0, [1.0]
    for k in range(2500):
        y = -10.0 * x
        x = x + 0.01 * (y if algorithm == "sampled" else y_prev) + kick[k]
        y_prev = y
        hand.append(x)
    # the same double operations in the same order as the Accumulator: measured bit-identical
    np.testing.assert_array_equal(r.columns["plant.x"], hand[::1 if interval is None else 3])


def test_progress_marks_are_the_same(test_fmus, kernel_runs):
    marks: dict[bool, list[tuple[int, int]]] = {True: [], False: []}
    for k in (True, False):
        simulate(loop(test_fmus), stop=25.0, step=0.01, signals={"kick": np.zeros(2501)}, record=["plant.x"],
                 kernel=k, progress=lambda done, n, k=k: marks[k].append((done, n)))
    assert marks[True] == marks[False] and len(marks[True]) == 2500 // 12 + 1  # every 12 steps, then the close


@pytest.mark.parametrize("algorithm", ["sampled", "jacobi"])
def test_fmu_failures_and_errors(test_fmus, kernel_runs, algorithm):
    # an Accumulator returning a failed step (discard) with a log message
    r, _ = both(kernel_runs, loop(test_fmus, fail_at=0.05), stop=0.2, step=0.01, algorithm=algorithm,
                signals={"kick": np.zeros(21)}, record=["plant.x"], fmu_logging={"plant": True})
    # Not only the same as the Python loop: the status, time, message and the rows up to the
    # failure are the hand values (x_{k+1} = 0.9 x_k sampled; 1, 1, 0.9, 0.8, ... Jacobi; test_master.py).
    assert (r.status, r.failed_at, r.steps) == ("failed", pytest.approx(0.05), 5)
    assert r.message.startswith("plant: fmi2DoStep(0.05, 0.01) returned discard")
    assert r.log["plant"] == ["[error] deliberate failure at t=0.05"]
    hand = [0.9**k for k in range(6)] if algorithm == "sampled" else [1.0, 1.0, 0.9, 0.8, 0.71, 0.63]
    np.testing.assert_allclose(r.columns["plant.x"], hand, rtol=1e-12)


@pytest.mark.parametrize("mode", [1, 2, 3])
@pytest.mark.parametrize("algorithm", ["sampled", "jacobi"])
def test_faulty_fmu(test_fmus, kernel_runs, mode, algorithm):
    s = System([Component("bad", test_fmus["Faulty"], {"mode": mode, "fault_at": 0.02}),
                Component("plant", test_fmus["Accumulator"], {"x0": 1.0})],
               [Connection(VarRef("plant", "x"), VarRef("bad", "u"))], {}, order=["bad", "plant"])
    r, _ = both(kernel_runs, s, stop=0.05, step=0.01, algorithm=algorithm, record=["bad.y", "plant.x"])
    assert r.status == ("unstable" if mode == 3 else "failed")


@pytest.mark.parametrize("algorithm", ["sampled", "jacobi"])
def test_range_limit(test_fmus, kernel_runs, algorithm):
    # gain +10: x grows by 10 % per step and leaves [-2, 2] after a few steps
    r, _ = both(kernel_runs, loop(test_fmus, gain=10.0), stop=1.0, step=0.01, algorithm=algorithm,
                signals={"kick": np.zeros(101)}, record=["plant.x"], limits={"plant.x": (-2.0, 2.0)})
    assert r.status == "unstable" and "out of range" in r.message


def test_interrupt_between_steps(test_fmus, kernel_runs):
    def ctrl_c_at_mark(done: int, n: int) -> None:
        if done == 504:  # a progress mark (every 12 steps)
            os.kill(os.getpid(), signal.SIGINT)

    r, _ = both(kernel_runs, loop(test_fmus), stop=25.0, step=0.01, signals={"kick": np.zeros(2501)},
                record=["plant.x"], progress=ctrl_c_at_mark)
    assert r.status == "interrupted" and r.steps == 505, (r.status, r.steps, r.message)


def scenario_run(kernel_runs: list[int], path: Path, stop: float, overrides: list[str] = (),
                 cases: list[str] | None = None) -> list[tuple[str, RunResult]]:
    """Every case of the scenario on the runner's signals (streams) and on whole-grid arrays."""
    sc = Scenario.load(path, [f"experiment.stop={stop}", *overrides])
    systems = prepare(sc, cases)
    m = sc.model
    sources = disturbances.build_sources(m.disturbances, sc.where, sc.path.parent)
    out = []
    for sigs in (case_signals(sc, sources), disturbances.evaluate(sources, signal_grid(sc), sc.where)):
        for case, system in systems.items():
            r, _ = both(kernel_runs, system, start=m.experiment.start, stop=m.experiment.stop,
                        step=m.experiment.step, algorithm=m.experiment.algorithm, signals=sigs,
                        record=list(m.record.variables), output_interval=m.record.interval, limits=dict(m.limits))
            out.append((case, r))
    return out


def assert_anchored(runs: list[tuple[str, RunResult]], passive_hammer, blow: float = 1.0) -> None:  # noqa: ANN001
    """Equal to the Python loop is not enough (both could be wrong): every run is ok, and the passive
    runs are the exact passive response (tests/conftest.py)."""
    assert all(r.ok for _, r in runs), [r.message for _, r in runs]
    passive = [r for case, r in runs if case == "passive"]
    assert passive
    for r in passive:
        x, v = (r.columns[c] for c in ("plant.x_p", "plant.v_p"))
        passive_hammer(r.time, x, v, blow=blow)


@pytest.mark.parametrize("algorithm", ["sampled", "jacobi"])
def test_hammer_scenario(kernel_runs, algorithm, passive_hammer):
    # the blow at 0.2 s, TDC and passive, streams (the runner's signals) and whole-grid arrays
    runs = scenario_run(kernel_runs, SCENARIOS / "hammer.yaml", 0.5,
                        [f"experiment.algorithm={algorithm}", "disturbances.blow.times=[0.2]"], ["passive", "tdc"])
    assert_anchored(runs, passive_hammer, blow=0.2)


def test_seismic_scenario(kernel_runs):
    assert all(r.ok for _, r in scenario_run(kernel_runs, SCENARIOS / "seismic.yaml", 1.0, [], ["tdc"]))


def test_unstable_tdc_loop(kernel_runs):
    # Mbar' = 2 without valve limits diverges after the blow at 1 s (as in tests/test_robust_runs.py)
    runs = scenario_run(kernel_runs, SCENARIOS / "hammer.yaml", 2.0,
                        ["components.controller.parameters.Mbar_p=2.0", "components.controller.parameters.v_limit=1e6",
                         "components.plant.parameters.valve_limit=1e6"], ["tdc"])
    assert all(r.status == "unstable" and "plant.P_chamber" in r.message for _, r in runs)


@pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native FMUs")
@pytest.mark.parametrize("algorithm", ["sampled", "jacobi"])
def test_native_scenario(kernel_runs, algorithm, passive_hammer):
    native.build_native()
    runs = scenario_run(kernel_runs, SCENARIOS / "hammer_native.yaml", 3.0, [f"experiment.algorithm={algorithm}"])
    assert {case for case, _ in runs} >= {"passive", "tdc"}
    for case, r in runs:
        assert r.status == ("unstable" if case == "tdc_literal" else "ok"), (case, r.message)
        if case == "passive":  # the native plant's names (hammer_native.yaml's map)
            passive_hammer(r.time, r.columns["plant.z_payload"], r.columns["plant.vel_payload"])


def test_observers_keep_the_kernel(test_fmus, kernel_runs):
    """An observer does not switch the kernel off: the kernel returns to Python after each step the
    observer asks for (every step for a plain `observe`, every 4th for `every = 4`), same bytes."""
    seen: list[tuple[str, int, float]] = []

    class Count:
        def observe(self, k: int, t: float) -> None:
            seen.append(("plain", k, t))

    class Sparse:
        every = 4

        def started(self, execution) -> None:  # noqa: ANN001
            seen.append(("started", execution.k, execution.time))

        def stepped(self, k: int, t: float) -> None:
            seen.append(("sparse", k, t))

        def finished(self, status: str) -> None:
            seen.append((status, -1, 0.0))

    kw = dict(stop=0.12, step=0.01, signals={"kick": np.zeros(13)}, record=["plant.x"])
    r, ref = both(kernel_runs, loop(test_fmus), observers=[Count(), Sparse()], **kw)
    plain = [k for what, k, _ in seen if what == "plain"]
    assert plain == list(range(12)) * 2  # both runs, kernel and Python loop
    sparse = [(k, t) for what, k, t in seen if what == "sparse"]
    assert sparse == [(3, pytest.approx(0.04)), (7, pytest.approx(0.08)), (11, pytest.approx(0.12))] * 2
    assert [w for w, _, _ in seen if w in ("started", "ok")] == ["started", "ok", "started", "ok"]
    assert_same(r, simulate(loop(test_fmus), **kw))


def test_environment_switch_and_a_missing_compiler_fall_back(test_fmus, kernel_runs, monkeypatch, tmp_path):
    monkeypatch.setenv("PVI_COSIM_KERNEL", "0")
    assert kernel.library() is None
    ref = simulate(loop(test_fmus), stop=0.1, step=0.01, signals={"kick": np.zeros(11)}, record=["plant.x"])
    assert ref.ok and not kernel_runs
    monkeypatch.delenv("PVI_COSIM_KERNEL")
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("PVI_COSIM_BUILD_DIR", str(tmp_path / "build"))
    assert kernel.library() is None
    assert "no-such-compiler" in str(kernel.unavailable_reason())
    r = simulate(loop(test_fmus), stop=0.1, step=0.01, signals={"kick": np.zeros(11)}, record=["plant.x"])
    assert not kernel_runs
    assert_same(r, ref)


def test_concurrent_first_builds_make_one_library(tmp_path):
    code = "from pvi_cosim.cosim.kernel import library; print(library().path)"
    env = {**os.environ, "PVI_COSIM_BUILD_DIR": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
             for _ in range(3)]
    paths = {p.communicate(timeout=120)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs)
    assert len(paths) == 1 and Path(paths.pop()).parent == tmp_path / "kernel"
    assert [p.name for p in (tmp_path / "kernel").iterdir() if not p.name.startswith(".")] != []
    assert not list((tmp_path / "kernel").glob("*.partial"))


def test_kernel_is_used_for_a_plain_simulate(test_fmus, kernel_runs):
    simulate(loop(test_fmus), stop=0.1, step=0.01, signals={"kick": np.zeros(11)}, record=["plant.x"])
    assert kernel_runs == [1]
    assert manipulators.is_stream(disturbances.evaluate_streams({}, 0.0, 0.01, 10, "x")["force"])


def faulty_scenario(tmp_path: Path, fmus: dict[str, Path], mode: int) -> Path:
    doc = {
        "name": "faulty",
        "components": {"bad": {"fmu": str(fmus["Faulty"]), "parameters": {"mode": mode, "fault_at": 0.02}},
                       "plant": {"fmu": str(fmus["Accumulator"]), "parameters": {"x0": 1.0}}},
        "connections": [{"from": "plant.x", "to": "bad.u"}],
        "experiment": {"stop": 0.05, "step": 0.01, "order": ["bad", "plant"]},
        "record": {"variables": ["bad.y", "plant.x"]},
    }
    path = tmp_path / "faulty.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("mode", [4, 5])
def test_watchdog_names_the_stuck_fmu_the_same_way(tmp_path, test_fmus, mode):
    # mode 4 sleeps inside do_step, mode 5 spins in Python: the same message and partial CSV either way
    scenario = faulty_scenario(tmp_path, test_fmus, mode)
    out: dict[str, tuple[str, bytes]] = {}
    for flag in ("1", "0"):
        res = tmp_path / f"out{flag}"
        p = subprocess.run([sys.executable, "-m", "pvi_cosim", "run", str(scenario), "--out", str(res),
                            "--quiet", "--no-plots", "--step-timeout", "1"], capture_output=True, text=True,
                           cwd=ROOT, timeout=60, env={**os.environ, "PVI_COSIM_KERNEL": flag})
        assert p.returncode == 1, p.stderr
        out[flag] = (p.stderr, (res / "default.csv").read_bytes())
    assert out["1"] == out["0"]
    assert "bad: fmi2DoStep(0.02, 0.01) did not return within the step timeout of 1 s" in out["1"][0]
    np.testing.assert_allclose(read_csv(tmp_path / "out1" / "default.csv")["time"], [0, 0.01, 0.02])


def test_gil_is_kept_only_for_fmus_that_run_python(test_fmus):
    from types import SimpleNamespace

    from pvi_cosim.fmi.fmu import FmuInfo

    python_fmu = {"g": SimpleNamespace(info=FmuInfo(test_fmus["Gain"]))}
    assert kernel.keeps_gil(python_fmu)
    if native.compiler() is not None:
        c_fmus = {n: SimpleNamespace(info=FmuInfo(p)) for n, p in native.build_native().items()}
        assert not kernel.keeps_gil(c_fmus)
        assert kernel.keeps_gil({**c_fmus, **python_fmu})
