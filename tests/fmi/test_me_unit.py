"""Model Exchange FMUs as units of the master (fmi/me_unit.py, fmi/solvers.py), on the C test FMUs of
tests/fmus/c/fmi2me and fmi3me, against analytic solutions and exact discrete sequences.

Where the tolerances come from:
- euler and rk4 on a linear ODE give a known discrete sequence (the method's amplification factor
  to the power of the step count): only rounding separates them, 1e-12 relative covers ~1000 steps.
- CVode keeps each step's local error near rtol (atol = rtol x nominal 1); the global error of
  these stable or polynomial problems measured 0.1-20 x rtol (see the comments at each check).
- a bouncing ball under RK4 is exact between bounces (the solution is a parabola, which RK4
  integrates without truncation error); only locating the bounce (bisection to 1e-13 s) is left.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import Component, SolverOptions, System, VarRef
from pvi_cosim.cosim.master import simulate
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.fmi.me_unit import MeInstance

VERSIONS = ("2", "3")
G, E, H0 = 9.81, 0.7, 1.0


def _run(fmu: Path, stop: float, step: float, record: list[str], solver: SolverOptions | None = None,
         params: dict | None = None, **kw) -> dict[str, np.ndarray]:
    comp = Component("m", fmu, dict(params or {}), solver=solver or SolverOptions())
    r = simulate(System([comp], [], inputs=kw.pop("inputs", {})), stop=stop, step=step,
                 record=[f"m.{n}" for n in record], **kw)
    assert r.status == "ok", r.message
    return {"t": r.time, **{n: r.columns[f"m.{n}"] for n in record}}


def bounce_times(n: int) -> list[float]:
    """The ball's first n impact times: fall from H0, then flights of 2 e^k v1 / g."""
    t1 = math.sqrt(2 * H0 / G)
    v1 = G * t1
    times = [t1]
    for k in range(1, n):
        times.append(times[-1] + 2 * E ** k * v1 / G)
    return times


def ball_height(t: np.ndarray) -> np.ndarray:
    """The analytic height: a parabola between impacts, starting each with speed e^k v1 upward."""
    tb = bounce_times(8)
    v1 = G * tb[0]
    h = H0 - 0.5 * G * t ** 2
    for k, t0 in enumerate(tb):
        after = t >= t0
        s = t[after] - t0
        h[after] = E ** (k + 1) * v1 * s - 0.5 * G * s ** 2
    return h


@pytest.mark.parametrize("v", VERSIONS)
def test_dahlquist_cvode_error_follows_the_tolerance(c_fmus: dict[str, Path], v: str) -> None:
    errors = {}
    for rtol in (1e-4, 1e-8):
        r = _run(c_fmus[f"Dahlquist{v}"], 5.0, 0.1, ["x"], SolverOptions(rtol=rtol), {"k": 1.0})
        errors[rtol] = float(np.max(np.abs(r["x"] - np.exp(-r["t"]))))
        # measured 1.1e-3 at rtol 1e-4 and 6.1e-8 at 1e-8 (x(0) = 1, over five time constants)
        assert errors[rtol] <= 20 * rtol, (rtol, errors[rtol])
    assert errors[1e-8] < errors[1e-4] / 100, errors  # a tighter tolerance really gives a closer result


@pytest.mark.parametrize("v", VERSIONS)
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_dahlquist_fixed_step_is_the_methods_discrete_sequence(c_fmus: dict[str, Path], v: str, method: str) -> None:
    k, step, sub = 2.0, 0.1, 0.025  # four substeps per communication interval
    r = _run(c_fmus[f"Dahlquist{v}"], 3.0, step, ["x"], SolverOptions(method=method, max_step=sub), {"k": k})
    z = -k * sub
    growth = 1 + z if method == "euler" else 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24
    n = np.rint(r["t"] / sub)
    np.testing.assert_allclose(r["x"], growth ** n, rtol=1e-12, atol=0)
    assert abs(r["x"][-1] / math.exp(-k * 3.0) - 1) > 1e-8  # the discrete sequence, not the exact solution


@pytest.mark.parametrize("v", VERSIONS)
def test_bouncing_ball_rk4_exact_between_located_bounces(c_fmus: dict[str, Path], v: str) -> None:
    r = _run(c_fmus[f"BouncingBall{v}"], 2.0, 0.01, ["h", "v", "bounces"], SolverOptions(method="rk4", max_step=1e-3))
    tb = bounce_times(5)
    assert tb[3] < 2.0 < tb[4]
    np.testing.assert_array_equal(r["bounces"], np.searchsorted(tb, r["t"], side="right"))
    # the impact is located to 1e-13 s: at 4.4 m/s that moves h by ~4e-13 (measured 4.5e-13)
    np.testing.assert_allclose(r["h"], ball_height(r["t"]), rtol=0, atol=5e-12)


@pytest.mark.parametrize("v", VERSIONS)
def test_bouncing_ball_cvode_state_events(c_fmus: dict[str, Path], v: str) -> None:
    rtol = 1e-8
    r = _run(c_fmus[f"BouncingBall{v}"], 2.0, 0.01, ["h", "bounces"], SolverOptions(rtol=rtol))
    np.testing.assert_array_equal(r["bounces"], np.searchsorted(bounce_times(5), r["t"], side="right"))
    err = float(np.max(np.abs(r["h"] - ball_height(r["t"]))))
    # measured 3.1e-8 (rtol 1e-8, atol 1e-8 m): the height error after four root-found bounces
    assert err <= 20 * rtol, err


@pytest.mark.parametrize("v", VERSIONS)
@pytest.mark.parametrize("step", [0.1, 0.3])
def test_stair_time_events_on_and_between_communication_points(c_fmus: dict[str, Path], v: str, step: float) -> None:
    r = _run(c_fmus[f"Stair{v}"], 6.0, step, ["counter"])
    # an event at t_k is handled inside the step ending there: the row at t_k shows the new value
    np.testing.assert_array_equal(r["counter"], np.floor(np.round(r["t"], 9)))


@pytest.mark.parametrize("v", VERSIONS)
@pytest.mark.parametrize("method", ["cvode", "euler", "rk4"])
def test_inputs_held_over_the_interval_and_discrete_inputs_in_event_mode(c_fmus: dict[str, Path], v: str,
                                                                        method: str) -> None:
    n, h = 50, 0.02
    k = np.arange(n + 1)
    signals = {"u": np.sin(k * 0.3) + 2.0, "tab.offset": (k // 7).astype(float)}
    r = _run(c_fmus[f"Integrator{v}"], n * h, h, ["y"], SolverOptions(method=method, rtol=1e-10),
             inputs={"u": [VarRef("m", "u")], "tab.offset": [VarRef("m", "offset")]}, signals=signals)
    # x' = u with u held from t_j to t_j+1, so x(t_j) = h * sum of the earlier samples; the row at t_j is
    # recorded before the inputs of t_j are set, so it shows the offset of t_j-1
    x = np.concatenate([[0.0], np.cumsum(signals["u"][:-1]) * h])
    offset = np.concatenate([[signals["tab.offset"][0]], signals["tab.offset"][:-1]])
    np.testing.assert_allclose(r["y"], x + offset, rtol=0, atol=1e-12)


@pytest.mark.parametrize("v", VERSIONS)
def test_agrees_with_fmpy_model_exchange(c_fmus: dict[str, Path], v: str) -> None:
    fmpy = pytest.importorskip("fmpy")
    rtol = 1e-8
    ref = fmpy.simulate_fmu(str(c_fmus[f"BouncingBall{v}"]), fmi_type="ModelExchange", stop_time=2.0,
                            output_interval=0.01, relative_tolerance=rtol, output=["h"], record_events=False)
    ours = _run(c_fmus[f"BouncingBall{v}"], 2.0, 0.01, ["h"], SolverOptions(rtol=rtol))
    t = ref["time"]
    assert len(t) == len(ours["t"]) and np.allclose(t, ours["t"])
    # both CVode with the same tolerances, but fmpy limits the step to stop / 50 and asks for the
    # output points (CV_NORMAL) where we take single steps: measured 1.4e-8 apart, 4.5e-8 from exact
    np.testing.assert_allclose(ours["h"], ref["h"], rtol=0, atol=5 * rtol)
    assert float(np.max(np.abs(ref["h"] - ball_height(t)))) <= 20 * rtol


def test_interface_choice(c_fmus: dict[str, Path]) -> None:
    ball = FmuInfo(c_fmus["BouncingBall2"])
    assert ball.interfaces == ("model-exchange",) and ball.interface("auto") == "model-exchange"
    assert FmuInfo(c_fmus["Counter2"]).interface("auto") == "co-simulation"
    only_me = "components.m.interface: FMU has no co-simulation interface .only model-exchange.: use interface: auto"
    with pytest.raises(BadInput, match=only_me):
        simulate(System([Component("m", c_fmus["BouncingBall2"], interface="co-simulation")], []), stop=0.1)
    with pytest.raises(BadInput, match="components.m.interface: FMU has no model-exchange interface"):
        simulate(System([Component("m", c_fmus["Counter2"], interface="model-exchange")], []), stop=0.1)
    with pytest.raises(BadInput, match="components.m.solver.method: 'bdf' is not a solver"):
        simulate(System([Component("m", c_fmus["BouncingBall2"], solver=SolverOptions(method="bdf"))], []), stop=0.1)


def test_event_counts_and_free(c_fmus: dict[str, Path]) -> None:
    with MeInstance(FmuInfo(c_fmus["BouncingBall2"]), "b", solver=SolverOptions(method="cvode")) as unit:
        unit.initialize(0.0, 1.0, {})
        for k in range(100):
            unit.do_step(k * 0.01, 0.01)
        # one impact before t = 1 (0.4515 s) and the crossing back to h > 0 just after it
        assert unit.events == {"time": 0, "state": 2, "step": 0}
    assert unit._fmu is None and unit._integrator is None


@pytest.mark.parametrize("name", [f"{m}{v}" for m in ("BouncingBall", "Dahlquist", "Stair", "Integrator")
                                  for v in VERSIONS])
def test_me_test_fmus_validate_clean(c_fmus: dict[str, Path], name: str) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(c_fmus[name])) == []
    assert FmuInfo(c_fmus[name]).interfaces == ("model-exchange",)
