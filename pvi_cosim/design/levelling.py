"""Design of the height-levelling loop (LevellingController) around a closed active loop.

The levelling command V_level is added to the active controller's command (docs/levelling.md). Below
1 Hz the valve lag, the 1 ms sampling and the delay do not matter, so the levelling design uses the
continuous linear models of the inner loops, from V_level to the payload height x:

* TDC (eq. (23), valve inverted, TDE exact at low frequency): the payload obeys the desired dynamics
  with V_level/M̄' as a jerk input, v̈ + K_D v̇ + K_P v̂ = V_level/M̄', v̂ the leaky (a = 2π a_leak)
  velocity estimate: x/V = (s + a) / (M̄' s² ((s + K_D)(s + a) + K_P)), a double integrator
  below a -- the constant-velocity and constant-acceleration modes TDC cannot see;
* PID: the plant (valve K/(τs+1), chamber, spring, diaphragm) in feedback with the PID on the
  accelerometer, x/V = P / (1 + P s² C), C = kd + kp/(s+a) + ki/(s+a)².

The levelling law is a PID on the low-pass filtered height, C_l = (kp + ki/s + kd s)/(s/ω_f + 1),
placed as a lead-lag around the crossover ω_c: zero of the lead at ω_c/3, filter pole at 3ω_c,
integral corner at ω_c/10, gain for |C_l G(jω_c)| = 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from pvi_cosim.toolchain.physics import plant_module

Frf = Callable[[np.ndarray], np.ndarray]


def tdc_inner(params: Mapping[str, Any]) -> Frf:
    """x/V_level [m/V] of the TDC loop at angular frequencies w [rad/s]."""
    mbar = float(params.get("Mbar_p", 0.04))
    wn = 2 * math.pi * float(params.get("f_n", 22.0))
    kd, kp = 2 * float(params.get("zeta", 1.0)) * wn, wn * wn
    a = 2 * math.pi * float(params.get("a_leak", 0.1))

    def frf(w: np.ndarray) -> np.ndarray:
        s = 1j * np.asarray(w, float)
        return (s + a) / (mbar * s**2 * ((s + kd) * (s + a) + kp))

    return frf


def pid_inner(params: Mapping[str, Any], plant_params: Mapping[str, Any] | None = None) -> Frf:
    """x/V_level [m/V] of the PID loop at angular frequencies w [rad/s] (linear plant model)."""
    plant = plant_module().PlantModel(dict(plant_params or {}))
    m, cd, k = plant.m, plant.cd, plant.stiffness
    a = 2 * math.pi * float(params.get("a_leak", 0.1))
    gains = {g: float(params[g]) for g in ("kp", "ki", "kd")}

    def frf(w: np.ndarray) -> np.ndarray:
        s = 1j * np.asarray(w, float)
        p = plant.K / (plant.tau * s + 1) * plant.Ap * plant.Cq / (s * (m * s**2 + cd * s + k))
        c = gains["kd"] + gains["kp"] / (s + a) + gains["ki"] / (s + a) ** 2
        return p / (1 + p * s**2 * c)

    return frf


def controller_frf(gains: Mapping[str, float], w: np.ndarray) -> np.ndarray:
    """C_l(jw) of the levelling law (continuous model; V per m of height error)."""
    s = 1j * np.asarray(w, float)
    return -(gains["kp"] + gains["ki"] / s + gains["kd"] * s) / (s / (2 * math.pi * gains["f_filter"]) + 1)


def design(inner: Frf, f_c: float) -> dict[str, float]:
    """Levelling gains for crossover f_c [Hz] around the inner loop ``inner`` (see the module doc)."""
    wc = 2 * math.pi * f_c
    wz, wp, wi = wc / 3, 3 * wc, wc / 10
    shape = {"kp": 1 + wi / wz, "ki": wi, "kd": 1 / wz, "f_filter": wp / (2 * math.pi)}
    g = abs(controller_frf(shape, np.array([wc]))[0] * inner(np.array([wc]))[0])
    k = 1.0 / g
    # The inner loops' x/V is positive at low frequency (more command, more air, higher payload),
    # so the law's sign (V = -C x) makes the loop negative feedback.
    return {"kp": k * shape["kp"], "ki": k * shape["ki"], "kd": k * shape["kd"], "f_filter": shape["f_filter"]}


def loop_margins(inner: Frf, gains: Mapping[str, float]) -> dict[str, float]:
    """Crossover [Hz], phase margin [deg] and closed-loop -3 dB bandwidth [Hz] of the levelling loop."""
    w = 2 * math.pi * np.logspace(-4, 1.5, 20000)
    loop = -controller_frf(gains, w) * inner(w)
    mag = np.abs(loop)
    i = int(np.flatnonzero(mag >= 1)[-1])
    pm = 180 + math.degrees(float(np.angle(loop[i])))
    pm = (pm + 180) % 360 - 180
    closed = np.abs(loop / (1 + loop))
    j = int(np.flatnonzero(closed >= 1 / math.sqrt(2))[-1])
    return {"crossover_hz": float(w[i] / (2 * math.pi)), "phase_margin_deg": pm,
            "bandwidth_hz": float(w[j] / (2 * math.pi)), "peak_closed_loop": float(closed.max())}

