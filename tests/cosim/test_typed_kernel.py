"""The typed C kernel (FMI 2.0 / 3.0, any numeric type) against the typed Python loop: the same runs,
bit for bit, and a spy making sure the kernel really ran (or, for what it leaves to Python, did not)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim import execution, kernel
from pvi_cosim.cosim.master import simulate
from pvi_cosim.toolchain import native

pytestmark = [pytest.mark.skipif(native.compiler() is None or not kernel.enabled(),
                                 reason="no C compiler for the step kernel, or PVI_COSIM_KERNEL=0"),
              pytest.mark.usefixtures("kernel_built")]


@pytest.fixture
def typed_runs(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    runs: list[int] = []
    real = execution.TypedKernelLoop

    def spy(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        runs.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(execution, "TypedKernelLoop", spy)
    return runs


def same(a: RunResult, b: RunResult) -> None:
    assert (a.status, a.message, a.failed_at, a.steps) == (b.status, b.message, b.failed_at, b.steps)
    assert a.time.tobytes() == b.time.tobytes() and list(a.columns) == list(b.columns)
    for name in a.columns:
        assert a.columns[name].dtype == b.columns[name].dtype, name
        assert a.columns[name].tobytes() == b.columns[name].tobytes(), name
    assert a.log == b.log


def both(runs: list[int], system: System, *, in_kernel: bool = True, **kw: object) -> RunResult:
    before = len(runs)
    a = simulate(system, kernel=True, **kw)
    assert len(runs) == before + int(in_kernel), "the typed kernel ran" if not in_kernel else "it did not"
    b = simulate(system, kernel=False, **kw)
    assert len(runs) == before + int(in_kernel)
    same(a, b)
    return a


def mixed(c_fmus: dict[str, Path], **steps: float) -> System:
    """FMI 2.0 and 3.0 units, Integer -> Int32 and back, a scaled Float64 -> Real, Integer -> Float32 as
    real, Boolean across versions, a table signal into an Int32 (c2 counts, f3 and f2 echo)."""
    conns = [("c2.count", "f3.i32_in", None, None), ("f3.i32_out", "f2.int_in", None, None),
             ("f3.echo_f64", "f2.len_in", None, 0.001), ("f2.int_out", "f3.f32_in", "real", None),
             ("f2.bool_out", "f3.bool_in", None, None), ("f3.u8_out", "f3.i16_in", None, None)]
    return System(
        components=[Component("c2", c_fmus["Counter2"], {"increment": 3}, steps.get("c2")),
                    Component("f3", c_fmus["Feedthrough3"], {}, steps.get("f3")),
                    Component("f2", c_fmus["Feedthrough2"], {}, steps.get("f2"))],
        connections=[Connection(VarRef.parse(s), VarRef.parse(t), cv, sc) for s, t, cv, sc in conns],
        inputs={"t.b": [VarRef("f2", "bool_in")], "t.u": [VarRef("f3", "u8_in")], "t.x": [VarRef("f3", "f64_in")]},
        order=["c2", "f3", "f2"])


RECORD = ["c2.count", "f3.i32_out", "f2.int_out", "f2.len_out", "f3.f32_out", "f3.bool_out", "f2.bool_out",
          "f3.u8_out", "f3.i16_out", "f3.f64_out"]


def signals(n: int) -> dict[str, np.ndarray]:
    k = np.arange(n + 1)
    return {"t.b": (k % 3 == 0).astype(float), "t.u": (k * 7 % 256).astype(float), "t.x": np.sin(0.3 * k)}


@pytest.mark.parametrize("algorithm", ["sampled", "jacobi"])
def test_mixed_system_same_bytes(c_fmus, typed_runs, algorithm):
    r = both(typed_runs, mixed(c_fmus), stop=3.0, step=0.01, algorithm=algorithm, signals=signals(300),
             record=RECORD, output_interval=0.03)
    assert r.ok, r.message
    assert r.columns["c2.count"][-1] == 3 * 300 and r.columns["f3.u8_out"].max() > 200  # not a trivial run


def test_multirate_typed_same_bytes(c_fmus, typed_runs):
    r = both(typed_runs, mixed(c_fmus, c2=0.02, f2=0.05), stop=3.0, step=0.01, signals=signals(300),
             record=RECORD)
    assert r.ok and r.columns["c2.count"][-1] == 3 * 150  # 150 steps of 0.02 s


def test_terminate_and_arrays_in_the_kernel(c_fmus, typed_runs):
    r = both(typed_runs, System([Component("t", c_fmus["Terminate3"])], []), stop=1.0, step=0.1, record=["t.count"])
    assert r.status == "finished_early" and r.columns["t.count"].tolist() == [0, 1, 2, 3, 4]
    r = both(typed_runs, System([Component("a", c_fmus["Array3"])], []), stop=0.5, step=0.1, record=["a.y", "a.n"])
    assert r.columns["a.n[2]"].tolist() == [0, -1, -2, -3, -4, -5]


def test_failures_and_guards_give_the_same_messages(c_fmus, typed_runs):
    s = System([Component("f", c_fmus["Feedthrough3"], {"fail_at": 0.25})], [], {"x": [VarRef("f", "f64_in")]})
    r = both(typed_runs, s, stop=1.0, step=0.05, signals={"x": np.zeros(21)}, record=["f.f64_out"])
    assert r.status == "failed" and "fmi3DoStep(0.25, 0.05) returned error" in r.message
    x = np.zeros(21)
    x[7] = 5.0
    s.components[0].parameters.clear()
    r = both(typed_runs, s, stop=1.0, step=0.05, signals={"x": x}, record=["f.f64_out"],
             limits={"f.f64_out": (-1.0, 1.0)})
    assert r.status == "unstable" and "f.f64_out = 5 is out of range" in r.message
    # 1e39 into a Float32 input: the kernel leaves this run to the typed loop (the value does not fit)
    s = System([Component("f", c_fmus["Feedthrough3"], {})], [], {"u": [VarRef("f", "f32_in")]})
    r = both(typed_runs, s, in_kernel=False, stop=0.3, step=0.1, signals={"u": np.array([0.0, 1e39, 0.0, 0.0])},
             record=["f.f32_out"])
    assert r.status == "unstable"


def test_convert_round_stays_in_python(c_fmus, typed_runs):
    s = mixed(c_fmus)
    s.connections.append(Connection(VarRef("f3", "f32_out"), VarRef("f2", "bool_in"), "round"))
    del s.inputs["t.b"]
    r = both(typed_runs, s, in_kernel=False, stop=0.5, step=0.1, signals=signals(5), record=RECORD)
    assert r.ok


def test_the_hammer_through_the_typed_kernel_is_the_real_kernel(typed_runs):
    """The PVI system sent to the typed path (`scale: 1.0`) gives the Real kernel's bytes in the typed kernel."""
    from pvi_cosim.scenario.prepare import case_signals, prepare, routed_signals
    from pvi_cosim.scenario.schema import Scenario
    from pvi_cosim.signals import disturbances

    hammer = Path(__file__).resolve().parents[2] / "scenarios" / "hammer.yaml"
    out = {}
    for name, extra in (("real", []), ("typed", ["connections.0.scale=1.0"])):
        sc = Scenario.load(hammer, ["experiment.stop=1.5", *extra])
        m = sc.model
        system = prepare(sc, ["tdc"])["tdc"]
        sources = disturbances.build_sources(m.disturbances, sc.where, sc.path.parent)
        sigs = routed_signals(sc, system, sources, case_signals(sc, sources))
        out[name] = simulate(system, stop=m.experiment.stop, step=m.experiment.step, signals=sigs,
                             record=list(m.record.variables), limits=dict(m.limits))
    assert typed_runs == [1]
    for name, col in out["real"].columns.items():
        assert col.tobytes() == out["typed"].columns[name].tobytes(), name
