"""PidController: PID baseline in flow-control mode (the competitor of the paper's ref. [7]).

Same interface and timing as TdcController: doStep(t, h) samples `acc_sensor` (its value at t) and
its outputs are the command for [t, t+h], held by the plant. L = h of each doStep, or, when
sample_period > 0, samples only when t reaches t0 + n*sample_period, with L = sample_period and the
outputs held in between. The law lives in `pid_law.py` (standard library only).
"""

from __future__ import annotations

import math
from typing import Any

from pid_law import PidLaw, PidParams
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status
from sample_clock import SampleClock

_SCHED_KEY = "__pid_schedule__"
_LAW_KEY = "__pid_law_state__"


class PidController(Fmi2Slave):
    description = (
        "PID baseline for a pneumatic vibration isolator in flow-control mode: "
        "V_valve = clip(-(kp v + ki x + kd a)) with v, x leaky integrals of the payload acceleration. "
        "Timing: doStep(t, h) samples acc_sensor (its value at t) and its outputs are the command for "
        "[t, t+h], to be held by the plant (ZOH). L = h, or sample_period when > 0."
    )

    UNITS = {
        "acc_sensor": "V",
        "V_valve": "V",
        "v_est": "m/s",
        "x_est": "m",
        "a_est": "m/s2",
        # kp [V/(m/s)] and ki [V/m] get their units once pvi_cosim/units.py defines them.
        "kd": "V/(m/s2)",
        "a_leak": "Hz",
        "sensor_sensitivity": "V/(m/s2)",
        "v_limit": "V",
        "sample_period": "s",
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.law = PidLaw(PidParams())
        self.acc_sensor = 0.0
        self.clock = SampleClock("PidController")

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

        real_param("kp", "proportional gain on the payload velocity [V/(m/s)]")
        real_param("ki", "integral gain on the displacement (leaky integral of the velocity) [V/m]")
        real_param("kd", "derivative gain (on the measured acceleration)")
        real_param("a_leak", "corner frequency of the leaky integrations 1/(s+c), c = 2 pi a_leak")
        real_param("sensor_sensitivity", "accelerometer sensitivity (10 V/g)")
        real_param("v_limit", "saturation of V_valve (+-v_limit)")
        real_param("sample_period", "controller sample period; 0 = every doStep is a sample with L = h")
        self.register_variable(
            Boolean(
                "enabled",
                causality=param,
                variability=tunable,
                description="false: passive isolator (V_valve = 0), estimators keep running",
                getter=lambda: p.enabled,
                setter=lambda value: setattr(p, "enabled", bool(value)),
            )
        )
        self.register_variable(
            Real("acc_sensor", causality=Fmi2Causality.input, description="payload accelerometer voltage")
        )
        law = self.law
        outputs = (
            ("V_valve", lambda: law.v_valve, "valve command, to be held by the plant over [t, t+h]"),
            ("v_est", lambda: law.v, "payload velocity estimate (leaky Tustin integral of a)"),
            ("x_est", lambda: law.x, "payload displacement estimate (leaky Tustin integral of v)"),
            ("a_est", lambda: law.a, "payload acceleration from the sensor voltage"),
        )
        for name, getter, description in outputs:
            self.register_variable(
                Real(
                    name,
                    causality=Fmi2Causality.output,
                    initial=Fmi2Initial.exact,
                    start=0.0,
                    description=description,
                    getter=getter,
                )
            )

    def do_step(self, current_time: float, step_size: float) -> bool:
        acc = self.acc_sensor
        if not math.isfinite(acc):
            self.log(f"PidController: non-finite acc_sensor = {acc} at t = {current_time}", Fmi2Status.error)
            return False
        if not step_size > 0.0:
            self.log(f"PidController: step size must be > 0, got {step_size}", Fmi2Status.error)
            return False
        period = self.law.p.sample_period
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
