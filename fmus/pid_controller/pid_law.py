"""Discrete PID baseline in flow-control mode, Python standard library only.

The competitor of the paper's reference [7]: the valve command is a PID on the payload velocity
estimated from the accelerometer, with the acceleration as its derivative and the (leaky) displacement
as its integral, so nothing is differentiated numerically:

    V_valve = clip(V_level - (kp v + ki x + kd a), +-v_limit)     (V_level: the height-levelling input)

Per sample k with sample period L (Tustin of the modified integration 1/(s + c), c = 2 pi a_leak):

    a_k = acc_k / sensor_sensitivity
    v_k = ((1 - cL/2) v_{k-1} + (L/2)(a_k + a_{k-1})) / (1 + cL/2)
    x_k = ((1 - cL/2) x_{k-1} + (L/2)(v_k + v_{k-1})) / (1 + cL/2)

At k = 0: a_{-1} = a_0, v_{-1} = v_0 (no start spike), x_{-1} = 0, the velocity filter from v_{-1} = 0.
The integral state is the displacement estimate itself, which saturation does not alter, so there is
no integrator wind-up to guard against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

G0 = 9.80665

STATE_FIELDS = ("started", "a", "v", "x", "v_valve")


@dataclass
class PidParams:
    # Defaults: a triple pole at 10 Hz for the nominal Table 2 plant (M' = 0.889 V/(m/s3),
    # B = 120.25 1/s2) without valve lag: kd = 3w M', kp = (3w^2 - B) M', ki = w^3 M'. To be tuned.
    kp: float = 10420.0  # V/(m/s)
    ki: float = 220500.0  # V/m
    kd: float = 167.6  # V/(m/s2)
    a_leak: float = 0.1  # Hz
    sensor_sensitivity: float = 10.0 / G0  # V/(m/s2)
    v_limit: float = 10.0  # V
    enabled: bool = True
    sample_period: float = 0.0  # s, used by the FMU wrapper only


class PidLaw:
    def __init__(self, params: PidParams | None = None, **overrides: float) -> None:
        self.p = params if params is not None else PidParams()
        for name, value in overrides.items():
            if not hasattr(self.p, name):
                raise TypeError(f"unknown PID parameter {name!r}")
            setattr(self.p, name, value)
        self.v_level = 0.0  # input: levelling command [V], added to the PID's command
        self.reset()

    def reset(self) -> None:
        self.started = False
        self.a = 0.0
        self.v = 0.0
        self.x = 0.0
        self.v_valve = 0.0

    def sample(self, acc_volts: float, L: float) -> float:
        p = self.p
        a = acc_volts / p.sensor_sensitivity
        half_cL = math.pi * p.a_leak * L
        g0, g1 = 1.0 - half_cL, 1.0 + half_cL
        if not self.started:
            self.started = True
            v = L * a / g1  # from v_{-1} = 0 with a_{-1} = a_0
            x = L * v / g1  # from x_{-1} = 0 with v_{-1} = v_0
        else:
            v = (g0 * self.v + 0.5 * L * (a + self.a)) / g1
            x = (g0 * self.x + 0.5 * L * (v + self.v)) / g1
        if p.enabled:
            cmd = self.v_level - (p.kp * v + p.ki * x + p.kd * a)
            lim = p.v_limit
            v_valve = lim if cmd > lim else (-lim if cmd < -lim else cmd)
        else:
            v_valve = 0.0
        self.a, self.v, self.x, self.v_valve = a, v, x, v_valve
        return v_valve

    def get_state(self) -> dict[str, float | bool]:
        return {name: getattr(self, name) for name in STATE_FIELDS}

    def set_state(self, state: dict[str, float | bool]) -> None:
        for name in STATE_FIELDS:
            setattr(self, name, state[name])
        self.started = bool(self.started)
