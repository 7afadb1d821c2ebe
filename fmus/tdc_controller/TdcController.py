"""TdcController: the time-delay controller of eq. (23) as an FMI 2.0 co-simulation slave.

Timing: in doStep(t, h) the controller takes one sample of `acc_sensor` as set before the call
(the value at t); its outputs after the call are the command for the interval that starts at t,
to be held by the plant over [t, t+h] (sampled-data loop with zero-order hold). The sample
period L of the law is the actual h of each doStep, unless `sample_period` > 0: then the
controller samples only when t reaches the next sample instant t0 + n*sample_period (within
1e-9 relative), holds its outputs between samples and uses L = sample_period. The law itself
lives in `tdc_law.py` (standard library only). See docs/controller.md.
"""

from __future__ import annotations

from typing import Any

from pythonfmu import Boolean, Integer
from sampled_controller import SampledController
from tdc_law import TdcLaw, TdcParams


class TdcController(SampledController):
    description = (
        "Time-delay control (TDC) of a pneumatic vibration isolator, eq. (23) with the first-order "
        "valve model, from a payload accelerometer. Timing: doStep(t, h) samples acc_sensor (its "
        "value at t) and its outputs are the command for [t, t+h], to be held by the plant (ZOH). "
        "L = h of each doStep, or, when sample_period > 0, samples are taken only when t reaches "
        "t0 + n*sample_period (outputs held in between) with L = sample_period."
    )

    UNITS = {
        "acc_sensor": "V",
        "V_valve": "V",
        "V_level": "V",
        "Hhat": "V",
        "u": "V",
        "Vc_prime": "V",
        "v_est": "m/s",
        "a_est": "m/s2",
        "jerk_est": "m/s3",
        "Mbar_p": "V/(m/s3)",
        "zeta": "1",
        "f_n": "Hz",
        "a_leak": "Hz",
        "valve_tau": "s",
        "sensor_sensitivity": "V/(m/s2)",
        "v_limit": "V",
        "sample_period": "s",
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(TdcLaw(TdcParams()), **kwargs)
        self.param("Mbar_p", "M̄' = M̄/K of eq. (23), TDC gain in valve volts per jerk")
        self.param("zeta", "damping ratio of the desired dynamics (K_D = 2 zeta w_n)")
        self.param("f_n", "natural frequency of the desired dynamics (w_n = 2 pi f_n, K_P = w_n^2)")
        self.param("a_leak", "corner frequency of the modified integration 1/(s+a), a = 2 pi a_leak")
        self.param("valve_tau", "servo-valve time constant tau of eq. (22), used by the valve inversion")
        self.param("sensor_sensitivity", "accelerometer sensitivity (10 V/g)")
        self.param("v_limit", "saturation of V_valve (+-v_limit)")
        self.param("sample_period", "controller sample period; 0 = every doStep is a sample with L = h")
        self.param(
            "enabled",
            "false: passive isolator (V_valve = 0), estimators keep running, V'_c held at 0",
            Boolean,
        )
        self.param(
            "valve_inversion",
            "true: V_c = (tau s + 1) V'_c by backward difference; false: V_c = V'_c",
            Boolean,
        )
        self.param(
            "jerk_delay",
            ("TDE jerk: 0 = jerk over [t_{k-1}, t_k] (standard discrete TDE); 1 = one sample older"),
            Integer,
        )

        outputs = (
            ("V_valve", "v_valve", "valve command, to be held by the plant over [t, t+h]"),
            ("Hhat", "hhat", "time-delay estimate of the net uncertainty H (eq. 19/29)"),
            ("u", "u", "desired-dynamics term M̄'(-K_D a - K_P v)"),
            ("Vc_prime", "vp", "V'_c of eq. (23) as applied (after anti-windup)"),
            ("v_est", "v", "payload velocity estimate (Tustin of 1/(s+a))"),
            ("a_est", "a", "payload acceleration from the sensor voltage"),
            ("jerk_est", "jerk", "payload jerk estimate (backward difference)"),
        )
        self.outputs(outputs)

    def check(self) -> str | None:
        jerk_delay = self.law.p.jerk_delay
        return None if jerk_delay in (0, 1) else f"jerk_delay must be 0 or 1, got {jerk_delay}"
