"""PidController: PID baseline in flow-control mode (the competitor of the paper's ref. [7]).

Same interface and timing as TdcController: doStep(t, h) samples `acc_sensor` (its value at t) and
its outputs are the command for [t, t+h], held by the plant. L = h of each doStep, or, when
sample_period > 0, samples only when t reaches t0 + n*sample_period, with L = sample_period and the
outputs held in between. The law lives in `pid_law.py` (standard library only).
"""

from __future__ import annotations

from typing import Any

from pid_law import PidLaw, PidParams
from pythonfmu import Boolean
from sampled_controller import SampledController


class PidController(SampledController):
    description = (
        "PID baseline for a pneumatic vibration isolator in flow-control mode: "
        "V_valve = clip(-(kp v + ki x + kd a)) with v, x leaky integrals of the payload acceleration. "
        "Timing: doStep(t, h) samples acc_sensor (its value at t) and its outputs are the command for "
        "[t, t+h], to be held by the plant (ZOH). L = h, or sample_period when > 0."
    )

    UNITS = {
        "acc_sensor": "V",
        "V_valve": "V",
        "V_level": "V",
        "v_est": "m/s",
        "x_est": "m",
        "a_est": "m/s2",
        "kp": "V/(m/s)",
        "ki": "V/m",
        "kd": "V/(m/s2)",
        "a_leak": "Hz",
        "sensor_sensitivity": "V/(m/s2)",
        "v_limit": "V",
        "sample_period": "s",
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(PidLaw(PidParams()), **kwargs)
        self.param("kp", "proportional gain on the payload velocity [V/(m/s)]")
        self.param("ki", "integral gain on the displacement (leaky integral of the velocity) [V/m]")
        self.param("kd", "derivative gain (on the measured acceleration)")
        self.param("a_leak", "corner frequency of the leaky integrations 1/(s+c), c = 2 pi a_leak")
        self.param("sensor_sensitivity", "accelerometer sensitivity (10 V/g)")
        self.param("v_limit", "saturation of V_valve (+-v_limit)")
        self.param("sample_period", "controller sample period; 0 = every doStep is a sample with L = h")
        self.param(
            "enabled",
            "false: passive isolator (V_valve = 0), estimators keep running",
            Boolean,
        )
        outputs = (
            ("V_valve", "v_valve", "valve command, to be held by the plant over [t, t+h]"),
            ("v_est", "v", "payload velocity estimate (leaky Tustin integral of a)"),
            ("x_est", "x", "payload displacement estimate (leaky Tustin integral of v)"),
            ("a_est", "a", "payload acceleration from the sensor voltage"),
        )
        self.outputs(outputs)
