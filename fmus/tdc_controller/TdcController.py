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

import math
from typing import Any

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status
from sample_clock import SampleClock
from tdc_law import TdcLaw, TdcParams

_SCHED_KEY = "__tdc_schedule__"
_LAW_KEY = "__tdc_law_state__"


class TdcController(Fmi2Slave):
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
        super().__init__(**kwargs)
        self.law = TdcLaw(TdcParams())
        self.acc_sensor = 0.0
        self.clock = SampleClock("TdcController")

        p = self.law.p
        param = Fmi2Causality.parameter
        tunable = Fmi2Variability.tunable

        def real_param(name: str, description: str) -> None:
            self.register_variable(
                Real(
                    name,
                    causality=param,
                    variability=tunable,
                    description=description,
                    getter=lambda: getattr(p, name),
                    setter=lambda value: setattr(p, name, float(value)),
                )
            )

        real_param("Mbar_p", "M̄' = M̄/K of eq. (23), TDC gain in valve volts per jerk")
        real_param("zeta", "damping ratio of the desired dynamics (K_D = 2 zeta w_n)")
        real_param("f_n", "natural frequency of the desired dynamics (w_n = 2 pi f_n, K_P = w_n^2)")
        real_param("a_leak", "corner frequency of the modified integration 1/(s+a), a = 2 pi a_leak")
        real_param("valve_tau", "servo-valve time constant tau of eq. (22), used by the valve inversion")
        real_param("sensor_sensitivity", "accelerometer sensitivity (10 V/g)")
        real_param("v_limit", "saturation of V_valve (+-v_limit)")
        real_param("sample_period", "controller sample period; 0 = every doStep is a sample with L = h")
        self.register_variable(
            Boolean(
                "enabled",
                causality=param,
                variability=tunable,
                description="false: passive isolator (V_valve = 0), estimators keep running, V'_c held at 0",
                getter=lambda: p.enabled,
                setter=lambda value: setattr(p, "enabled", bool(value)),
            )
        )
        self.register_variable(
            Boolean(
                "valve_inversion",
                causality=param,
                variability=tunable,
                description="true: V_c = (tau s + 1) V'_c by backward difference; false: V_c = V'_c",
                getter=lambda: p.valve_inversion,
                setter=lambda value: setattr(p, "valve_inversion", bool(value)),
            )
        )
        self.register_variable(
            Integer(
                "jerk_delay",
                causality=param,
                variability=tunable,
                description=("TDE jerk: 0 = jerk over [t_{k-1}, t_k] (standard discrete TDE); 1 = one sample older"),
                getter=lambda: p.jerk_delay,
                setter=lambda value: setattr(p, "jerk_delay", int(value)),
            )
        )

        self.register_variable(
            Real("acc_sensor", causality=Fmi2Causality.input, description="payload accelerometer voltage")
        )

        law = self.law
        out = Fmi2Causality.output
        exact = Fmi2Initial.exact
        outputs = (
            ("V_valve", lambda: law.v_valve, "valve command, to be held by the plant over [t, t+h]"),
            ("Hhat", lambda: law.hhat, "time-delay estimate of the net uncertainty H (eq. 19/29)"),
            ("u", lambda: law.u, "desired-dynamics term M̄'(-K_D a - K_P v)"),
            ("Vc_prime", lambda: law.vp, "V'_c of eq. (23) as applied (after anti-windup)"),
            ("v_est", lambda: law.v, "payload velocity estimate (Tustin of 1/(s+a))"),
            ("a_est", lambda: law.a, "payload acceleration from the sensor voltage"),
            ("jerk_est", lambda: law.jerk, "payload jerk estimate (backward difference)"),
        )
        for name, getter, description in outputs:
            self.register_variable(
                Real(name, causality=out, initial=exact, start=0.0, description=description, getter=getter)
            )

    def do_step(self, current_time: float, step_size: float) -> bool:
        acc = self.acc_sensor
        if not math.isfinite(acc):
            self.log(f"TdcController: non-finite acc_sensor = {acc} at t = {current_time}", Fmi2Status.error)
            return False
        p = self.law.p
        if p.jerk_delay not in (0, 1):
            self.log(f"TdcController: jerk_delay must be 0 or 1, got {p.jerk_delay}", Fmi2Status.error)
            return False
        if not step_size > 0.0:
            self.log(f"TdcController: step size must be > 0, got {step_size}", Fmi2Status.error)
            return False
        period = p.sample_period
        if period <= 0.0:
            self.law.sample(acc, step_size)
            return True
        take, warning = self.clock.due(current_time, step_size, period)
        if warning:
            self.log(warning, Fmi2Status.warning)
        if take:
            self.law.sample(acc, period)
        return True

    def _get_fmu_state(self) -> dict[str, Any]:
        state = super()._get_fmu_state()
        state[_LAW_KEY] = self.law.get_state()
        state[_SCHED_KEY] = self.clock.get_state()
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        state = dict(state)
        law_state = state.pop(_LAW_KEY)
        sched = state.pop(_SCHED_KEY)
        super()._set_fmu_state(state)
        self.law.set_state(law_state)
        self.clock.set_state(sched)
