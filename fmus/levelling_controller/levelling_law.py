"""Height levelling of the isolator: a slow loop from a displacement sensor to the valve command.

Standard library only (packed into the LevellingController FMU; plain-Python loops import it too).
A real pneumatic isolator holds the payload's height with a levelling valve fed by a height sensor;
here the levelling command is a voltage that the active controller adds to its own command (so that
a time-delay controller does not estimate it away as part of its uncertainty H; docs/interfaces.md).

Per sample k with period L:

    x_m  = x_k + n_k                                   (displacement sensor, white noise n, rms noise_rms)
    xf_k = xf_{k-1} + (1 - exp(-w_f L)) (x_m - xf_{k-1})  (first-order low-pass, exact for a held input)
    d_k  = (xf_k - xf_{k-1}) / L                       (velocity of the filtered height)
    I_k  = I_{k-1} + L xf_k                            (held while the output saturates: no wind-up)
    V    = clip(-(kp xf_k + ki I_k + kd d_k), +-v_limit)

At k = 0: xf_{-1} = x_m (no start transient), I_{-1} = 0. See docs/levelling.md.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

STATE_FIELDS = ("started", "xf", "integral", "v_level")


@dataclass
class LevellingParams:
    kp: float = 0.0  # V/m
    ki: float = 0.0  # V/(m.s)
    kd: float = 0.0  # V/(m/s)
    f_filter: float = 1.0  # Hz, low-pass on the measured height
    v_limit: float = 1.0  # V, authority of the levelling command
    noise_rms: float = 0.0  # m, displacement sensor noise per sample
    noise_seed: int = 0
    enabled: bool = True

    def check(self) -> str | None:
        for name in ("kp", "ki", "kd", "f_filter", "v_limit", "noise_rms"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                return f"{name} must be finite and >= 0, got {value}"
        if self.f_filter <= 0.0:
            return f"f_filter must be > 0, got {self.f_filter}"
        return None


class LevellingLaw:
    def __init__(self, params: LevellingParams | None = None, **overrides: float) -> None:
        self.p = params if params is not None else LevellingParams()
        for name, value in overrides.items():
            if not hasattr(self.p, name):
                raise TypeError(f"unknown levelling parameter {name!r}")
            setattr(self.p, name, value)
        self.rng = random.Random(0)
        self.reset()

    def reset(self) -> None:
        self.started = False
        self.xf = 0.0
        self.integral = 0.0
        self.v_level = 0.0
        self.rng.seed(int(self.p.noise_seed))

    def sample(self, x: float, L: float) -> float:
        """Take one sample of the payload height x [m]; return the levelling command [V]."""
        p = self.p
        xm = x + self.rng.gauss(0.0, p.noise_rms) if p.noise_rms > 0.0 else x
        if not self.started:
            self.started = True
            xf_prev = xm
        else:
            xf_prev = self.xf
        xf = xf_prev + (1.0 - math.exp(-2.0 * math.pi * p.f_filter * L)) * (xm - xf_prev)
        d = (xf - xf_prev) / L
        integral = self.integral + L * xf
        cmd = -(p.kp * xf + p.ki * integral + p.kd * d)
        lim = p.v_limit
        if cmd > lim or cmd < -lim:
            cmd = lim if cmd > 0.0 else -lim
            integral = self.integral
        self.xf, self.integral = xf, integral
        self.v_level = cmd if p.enabled else 0.0
        return self.v_level

    def get_state(self) -> dict:
        version, internal, gauss_next = self.rng.getstate()
        state = {name: getattr(self, name) for name in STATE_FIELDS}
        state["rng"] = [version, list(internal), gauss_next]
        return state

    def set_state(self, state: dict) -> None:
        for name in STATE_FIELDS:
            setattr(self, name, state[name])
        self.started = bool(self.started)
        rng = state["rng"]
        self.rng.setstate((int(rng[0]), tuple(int(i) for i in rng[1]), rng[2]))
