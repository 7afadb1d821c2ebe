"""LevellingController: slow height levelling of a pneumatic isolator as an FMI 2.0 co-simulation slave.

Timing as the other controllers: doStep(t, h) samples `x_meas` (its value at t, the payload height
from a displacement sensor) and its output `V_level` is the levelling command for [t, t+h]. The
active controller adds V_level to its own valve command (docs/interfaces.md, role `levelling`). The
law lives in `levelling_law.py` (standard library only); see docs/levelling.md.
"""

from __future__ import annotations

import math
from typing import Any

from fast_reals import FastReals
from levelling_law import LevellingLaw, LevellingParams
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

_CONVERT = {Real: float, Boolean: bool, Integer: int}

PARAMETERS = (
    ("kp", Real, "V/m", "proportional gain on the filtered height"),
    ("ki", Real, "V/(m.s)", "integral gain on the filtered height"),
    ("kd", Real, "V/(m/s)", "derivative gain on the filtered height"),
    ("f_filter", Real, "Hz", "corner of the first-order low-pass on the measured height"),
    ("v_limit", Real, "V", "authority of the levelling command (+-v_limit)"),
    ("noise_rms", Real, "m", "displacement sensor noise rms per sample"),
    ("noise_seed", Integer, None, "seed of the displacement sensor noise"),
    ("enabled", Boolean, None, "false: V_level = 0 (no levelling)"),
)


class LevellingController(FastReals, Fmi2Slave):
    #: Outputs change only in doStep: none reads an input directly (ModelStructure dependencies="").
    FEEDTHROUGH: dict = {}

    description = (
        "Height levelling of a pneumatic vibration isolator: a slow PID on the low-pass filtered payload "
        "height, V_level = clip(-(kp xf + ki int xf + kd dxf/dt)). Timing: doStep(t, h) samples x_meas "
        "(its value at t); V_level is the command for [t, t+h], added by the active controller to its own."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)
    UNITS = {"x_meas": "m", "V_level": "V", "x_filtered": "m",
             **{name: unit for name, _kind, unit, _d in PARAMETERS if unit}}

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.law = LevellingLaw(LevellingParams())
        self.x_meas = 0.0
        var = Real("x_meas", causality=Fmi2Causality.input, description="payload height from the displacement sensor")
        self.register_variable(var)
        self.fast_set(var.value_reference, self, "x_meas")
        self.fast_get(var.value_reference, self, "x_meas")
        p = self.law.p
        for name, kind, _unit, description in PARAMETERS:
            variability = Fmi2Variability.fixed if name == "noise_seed" else Fmi2Variability.tunable
            self.register_variable(kind(name, causality=Fmi2Causality.parameter, variability=variability,
                                        description=description, getter=_getter(p, name),
                                        setter=_setter(p, name, _CONVERT[kind])))
        law = self.law
        for name, attr, description in (("V_level", "v_level", "levelling command for [t, t+h]"),
                                        ("x_filtered", "xf", "low-pass filtered height")):
            out = Real(name, causality=Fmi2Causality.output, initial=Fmi2Initial.exact, start=0.0,
                       description=description, getter=_getter(law, attr))
            self.register_variable(out)
            self.fast_get(out.value_reference, law, attr)

    def exit_initialization_mode(self) -> None:
        problem = self.law.p.check()
        if problem:
            self.log(f"LevellingController: {problem}", Fmi2Status.error)
            raise ValueError(problem)
        self.law.reset()

    def do_step(self, current_time: float, step_size: float) -> bool:
        x = self.x_meas
        problem = self.law.p.check()
        if problem or not math.isfinite(x) or not step_size > 0.0:
            why = problem or (f"non-finite x_meas = {x}" if not math.isfinite(x) else f"step size {step_size} <= 0")
            self.log(f"LevellingController: {why} at t = {current_time}", Fmi2Status.error)
            return False
        self.law.sample(x, step_size)
        return True

    def _get_fmu_state(self) -> dict[str, Any]:
        state = super()._get_fmu_state()
        state["__law_state__"] = self.law.get_state()
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        state = dict(state)
        law_state = state.pop("__law_state__")
        super()._set_fmu_state(state)
        self.law.set_state(law_state)


def _getter(obj: Any, name: str) -> Any:
    return lambda: getattr(obj, name)


def _setter(obj: Any, name: str, convert: Any) -> Any:
    return lambda value: setattr(obj, name, convert(value))
