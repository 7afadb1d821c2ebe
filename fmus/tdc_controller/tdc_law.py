"""Discrete time-delay control (TDC) law of eq. (23), Python standard library only.

The law is shared by the `TdcController` FMU (which wraps it) and by plain-Python loops such as
benchmarks and tests. One call of `TdcLaw.sample(acc_volts, L)` is one sampling instant k with
sample period L; see docs/controller.md for the equations and the timing contract.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

G0 = 9.80665

#: Names of the internal state, in the order of `TdcLaw.get_state()`.
STATE_FIELDS = (
    "started",
    "a",
    "v",
    "jerk",
    "hhat",
    "u",
    "vp",
    "v_valve",
)


@dataclass
class TdcParams:
    """Parameters of the law (units as in the FMU)."""

    Mbar_p: float = 0.04  # V/(m/s3), M̄' = M̄/K
    zeta: float = 1.0  # 1, damping ratio of the desired dynamics
    f_n: float = 22.0  # Hz, natural frequency of the desired dynamics
    a_leak: float = 0.1  # Hz, corner of the modified integration 1/(s+a), a = 2 pi a_leak
    valve_tau: float = 0.005  # s, valve time constant tau of eq. (22)
    sensor_sensitivity: float = 10.0 / G0  # V/(m/s2), 10 V/g
    v_limit: float = 10.0  # V, saturation of the valve command
    enabled: bool = True  # False: passive isolator, V_valve = 0
    valve_inversion: bool = True  # apply V_c = (tau s + 1) V'_c
    jerk_delay: int = 0  # 0: jerk over [t_{k-1}, t_k]; 1: the jerk one sample older
    sample_period: float = 0.0  # s, 0 = every call is a sample (used by the FMU wrapper only)

    def check(self) -> str | None:
        """None when the parameters are usable, else a message saying what is wrong."""
        if self.jerk_delay not in (0, 1):
            return f"jerk_delay must be 0 or 1, got {self.jerk_delay}"
        for name in ("Mbar_p", "zeta", "f_n", "a_leak", "valve_tau", "sensor_sensitivity", "v_limit"):
            value = getattr(self, name)
            if not math.isfinite(value):
                return f"{name} must be finite, got {value}"
        if self.sensor_sensitivity == 0.0:
            return "sensor_sensitivity must not be 0"
        if self.valve_tau < 0.0 or self.a_leak < 0.0 or self.v_limit < 0.0:
            return "valve_tau, a_leak and v_limit must be >= 0"
        if not (self.sample_period >= 0.0 and math.isfinite(self.sample_period)):
            return f"sample_period must be finite and >= 0, got {self.sample_period}"
        return None


class TdcLaw:
    """TDC of eq. (23) with the first-order valve model, in discrete form.

    Per sample k (period L):

    - a_k = acc_k / sensor_sensitivity
    - v_k = ((1 - aL/2) v_{k-1} + (L/2)(a_k + a_{k-1})) / (1 + aL/2)   (Tustin of 1/(s+a))
    - jerk_k = (a_k - a_{k-1}) / L
    - Hhat_k = Vp_{k-1} - Mbar_p * j,  j = jerk_k (jerk_delay 0) or jerk_{k-1} (jerk_delay 1)
    - u_k = Mbar_p (-K_D a_k - K_P v_k)
    - Vp_k = Hhat_k + u_k + V_level   (the height-levelling command, an input; see docs/levelling.md)
    - Vc_k = Vp_k + (tau/L)(Vp_k - Vp_{k-1})   (valve inversion, else Vc_k = Vp_k)
    - V_valve = clip(Vc_k, +-v_limit); if clipped, Vp_k is recomputed from V_valve (anti-windup)

    At k = 0: a_{-1} = a_0, jerk_{-1} = 0, v_{-1} = 0, Vp_{-1} = 0.
    """

    def __init__(self, params: TdcParams | None = None, **overrides: float) -> None:
        self.p = params if params is not None else TdcParams()
        for name, value in overrides.items():
            if not hasattr(self.p, name):
                raise TypeError(f"unknown TDC parameter {name!r}")
            setattr(self.p, name, value)
        self.v_level = 0.0  # input: levelling command [V], added to V'_c so the TDE does not cancel it
        self.reset()

    def reset(self) -> None:
        """Back to the state before the first sample."""
        self.started = False
        # Results of the latest sample: the outputs, and the k-1 values of the next sample.
        self.a = 0.0
        self.v = 0.0
        self.jerk = 0.0
        self.hhat = 0.0
        self.u = 0.0
        self.vp = 0.0
        self.v_valve = 0.0

    def sample(self, acc_volts: float, L: float) -> float:
        """Take one sample of the accelerometer voltage; return the valve command V_valve."""
        p = self.p
        a = acc_volts / p.sensor_sensitivity
        if not self.started:
            self.started = True
            a_prev = a
            jerk_prev = 0.0
            v_prev = 0.0
            vp_prev = 0.0
        else:
            a_prev = self.a
            jerk_prev = self.jerk
            v_prev = self.v
            vp_prev = self.vp

        half_aL = math.pi * p.a_leak * L  # (2 pi a_leak) L / 2
        v = ((1.0 - half_aL) * v_prev + 0.5 * L * (a + a_prev)) / (1.0 + half_aL)
        jerk = (a - a_prev) / L
        j = jerk if p.jerk_delay == 0 else jerk_prev

        w_n = 2.0 * math.pi * p.f_n
        hhat = vp_prev - p.Mbar_p * j
        u = p.Mbar_p * (-2.0 * p.zeta * w_n * a - w_n * w_n * v)

        if p.enabled:
            vp = hhat + u + self.v_level
            r = p.valve_tau / L if p.valve_inversion else 0.0
            vc = vp + r * (vp - vp_prev)
            lim = p.v_limit
            if vc > lim or vc < -lim:
                v_valve = lim if vc > 0.0 else -lim
                # Anti-windup: the V'_c consistent with the applied command, so that the next
                # TDE uses the flow that was really commanded.
                vp = (v_valve + r * vp_prev) / (1.0 + r)
            else:
                v_valve = vc
        else:
            vp = 0.0
            v_valve = 0.0

        self.a = a
        self.v = v
        self.jerk = jerk
        self.vp = vp
        self.hhat = hhat
        self.u = u
        self.v_valve = v_valve
        return v_valve

    def get_state(self) -> dict[str, float | bool]:
        """A fresh JSON-serializable snapshot of the internal state."""
        return {name: getattr(self, name) for name in STATE_FIELDS}

    def set_state(self, state: dict[str, float | bool]) -> None:
        for name in STATE_FIELDS:
            setattr(self, name, state[name])
        self.started = bool(self.started)

    def params_dict(self) -> dict[str, float | bool | int]:
        return asdict(self.p)
