"""Plain-Python closed loops of the built-in plant and a controller law, without FMI.

Design searches (PID tuning, the `tdc_tuned` search) evaluate hundreds of candidate gains; going
through FMI for each would cost several times more than the physics. These loops import the very
modules the FMUs wrap (``fmus/pvi_plant/pvi_plant_model.py``, ``fmus/tdc_controller/tdc_law.py``,
``fmus/pid_controller/pid_law.py``) and reproduce the master's ``sampled`` ordering exactly: at
``t_k`` the law samples ``acc_sensor``, then the plant advances over ``[t_k, t_k + L]`` holding the
command, the force ``F_d[k]`` and the base ``x_b[k] + v_b[k] s + a_b[k] s^2 / 2``. A test checks that a
loop and the co-simulation of the same scenario case give the same payload acceleration.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from pvi_cosim.toolchain.physics import levelling_module, pid_module, plant_module, tdc_module


class Law(Protocol):
    def sample(self, acc_volts: float, L: float) -> float: ...


def make_law(kind: str, params: Mapping[str, Any] | None = None) -> Law:
    """A fresh law: ``kind`` is ``"tdc"``, ``"pid"`` or ``"levelling"``; ``params`` as the FMU's parameters."""
    if kind == "tdc":
        return tdc_module().TdcLaw(**dict(params or {}))
    if kind == "pid":
        return pid_module().PidLaw(**dict(params or {}))
    if kind == "levelling":
        return levelling_module().LevellingLaw(**dict(params or {}))
    raise ValueError(f"unknown law kind {kind!r} (expected 'tdc', 'pid' or 'levelling')")


def run_loop(law: Law | None, plant_params: Mapping[str, Any] | None, step: float, *,
             force: np.ndarray | None = None, x_base: np.ndarray | None = None,
             v_base: np.ndarray | None = None, a_base: np.ndarray | None = None,
             n_steps: int | None = None, stop_if: float | None = None,
             levelling: Law | None = None) -> dict[str, np.ndarray]:
    """Run plant + law over ``n_steps`` steps of ``step`` [s] from t = 0.

    Signals (N+1 samples on the grid ``k * step``; missing ones are zero): ``force`` [N] on the
    payload, base displacement ``x_base`` [m], velocity ``v_base`` [m/s], acceleration ``a_base``
    [m/s2]. ``law=None`` is the passive isolator (valve closed). ``stop_if`` [m/s2]: stop early
    (remaining samples NaN) once ``|a_p|`` exceeds it -- a diverging candidate need not be run out.
    ``levelling``: a levelling law (order [levelling, controller, plant] as in the scenarios): at
    ``t_k`` it samples ``x_rel`` (height above the base); its command becomes the controller's
    ``V_level`` input.

    Returns columns sampled at ``t_k`` (k = 0..N) like a recorded run: ``time``, ``a_p`` [m/s2],
    ``x_p`` [m], ``acc_sensor`` [V], ``V_valve`` [V] (the command held over the interval ending
    at ``t_k``; 0 at k = 0); with a TDC law also ``Hhat`` and ``Vc_prime``, with levelling ``V_level``
    (like ``V_valve``, row k + 1 holds the output of the sample at ``t_k``, as the master records it).
    """
    sigs = [s for s in (force, x_base, v_base, a_base) if s is not None]
    if n_steps is None:
        if not sigs:
            raise ValueError("give n_steps or at least one signal")
        n_steps = len(sigs[0]) - 1
    zeros = np.zeros(n_steps + 1)
    f = (zeros if force is None else np.asarray(force, float)).tolist()
    xb = (zeros if x_base is None else np.asarray(x_base, float)).tolist()
    vb = (zeros if v_base is None else np.asarray(v_base, float)).tolist()
    ab = (zeros if a_base is None else np.asarray(a_base, float)).tolist()
    plant = plant_module().PlantModel(dict(plant_params or {}))
    plant.reset((0.0, xb[0], vb[0], ab[0], f[0]))  # the master sets the inputs at t_0 before initialization
    a_p = np.full(n_steps + 1, np.nan)
    x_p = np.full(n_steps + 1, np.nan)
    acc = np.full(n_steps + 1, np.nan)
    vv = np.zeros(n_steps + 1)
    a_p[0], x_p[0], acc[0] = plant.a_p, plant.x_p, plant.acc_sensor
    limit = float("inf") if stop_if is None else float(stop_if)
    tde = law is not None and hasattr(law, "hhat")
    hhat = np.zeros(n_steps + 1) if tde else None
    vcp = np.zeros(n_steps + 1) if tde else None
    vlev = np.zeros(n_steps + 1) if levelling is not None else None
    for k in range(n_steps):
        if levelling is not None:
            lv = levelling.sample(plant.x_rel, step)
            vlev[k + 1] = lv
            if law is not None:
                law.v_level = lv  # type: ignore[attr-defined]
        v = law.sample(plant.acc_sensor, step) if law is not None else 0.0
        if tde:
            hhat[k + 1], vcp[k + 1] = law.hhat, law.vp  # type: ignore[attr-defined]
        plant.step(k * step, step, (v, xb[k], vb[k], ab[k], f[k]))
        a_p[k + 1], x_p[k + 1], acc[k + 1], vv[k + 1] = plant.a_p, plant.x_p, plant.acc_sensor, v
        if not abs(plant.a_p) <= limit:
            break
    out = {"time": np.arange(n_steps + 1) * step, "a_p": a_p, "x_p": x_p, "acc_sensor": acc, "V_valve": vv}
    if tde:
        out["Hhat"], out["Vc_prime"] = hhat, vcp
    if vlev is not None:
        out["V_level"] = vlev
    return out
