"""Base of the sampled controller FMUs: one accelerometer input, a discrete law, a sample clock.

The subclass gives its law object (with `.p` parameters, `sample(acc, L)`, `get_state()`,
`set_state()`), registers its parameters with `param()` and its outputs with `outputs()`, and may
override `check()` to refuse parameter values. Standard library + pythonfmu only.
"""

from __future__ import annotations

import math
from operator import attrgetter
from typing import Any

from fast_reals import FastReals
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status
from sample_clock import SampleClock

_CONVERT = {Real: float, Boolean: bool, Integer: int}


class SampledController(FastReals, Fmi2Slave):
    #: Outputs change only in doStep: none reads an input directly (ModelStructure dependencies="").
    FEEDTHROUGH: dict = {}

    def __init__(self, law: Any, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.law = law
        self.acc_sensor = 0.0
        self.clock = SampleClock(type(self).__name__)
        var = Real("acc_sensor", causality=Fmi2Causality.input, description="payload accelerometer voltage")
        self.register_variable(var)
        self.fast_set(var.value_reference, self, "acc_sensor")
        self.fast_get(var.value_reference, self, "acc_sensor")
        # The height-levelling command (docs/levelling.md), added by the law to its own command.
        var = Real("V_level", causality=Fmi2Causality.input,
                   description="height-levelling command added to the valve command (0 = no levelling)",
                   getter=lambda: law.v_level, setter=lambda value: setattr(law, "v_level", float(value)))
        self.register_variable(var)
        self.fast_set(var.value_reference, law, "v_level")
        self.fast_get(var.value_reference, law, "v_level")

    def param(self, name: str, description: str, kind: type = Real) -> None:
        """Register the law's parameter `name` as a tunable FMU parameter."""
        p, convert = self.law.p, _CONVERT[kind]
        self.register_variable(
            kind(
                name,
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.tunable,
                description=description,
                getter=lambda: getattr(p, name),
                setter=lambda value: setattr(p, name, convert(value)),
            )
        )

    def outputs(self, table: tuple) -> None:
        """Register (name, attribute of the law, description) rows as outputs with start value 0."""
        law = self.law
        for name, attr, description in table:
            var = Real(
                name,
                causality=Fmi2Causality.output,
                initial=Fmi2Initial.exact,
                start=0.0,
                description=description,
                getter=_bound(attrgetter(attr), law),
            )
            self.register_variable(var)
            self.fast_get(var.value_reference, law, attr)

    def check(self) -> str | None:
        """A message when the parameters cannot run, else None."""
        return None

    def do_step(self, current_time: float, step_size: float) -> bool:
        acc = self.acc_sensor
        law = self.law
        if math.isfinite(acc) and step_size > 0.0 and law.p.sample_period <= 0.0 and self.check() is None:
            law.sample(acc, step_size)  # the usual step, tested first: every doStep is a sample
            return True
        owner = type(self).__name__
        if not math.isfinite(acc):
            self.log(f"{owner}: non-finite acc_sensor = {acc} at t = {current_time}", Fmi2Status.error)
            return False
        problem = self.check()
        if problem:
            self.log(f"{owner}: {problem}", Fmi2Status.error)
            return False
        if not step_size > 0.0:
            self.log(f"{owner}: step size must be > 0, got {step_size}", Fmi2Status.error)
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

    # pythonfmu's state holds only registered variables: add the law's and the clock's state.
    def _get_fmu_state(self) -> dict[str, Any]:
        state = super()._get_fmu_state()
        state["__law_state__"] = self.law.get_state()
        state["__schedule__"] = self.clock.get_state()
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        state = dict(state)
        law_state = state.pop("__law_state__")
        schedule = state.pop("__schedule__")
        super()._set_fmu_state(state)
        self.law.set_state(law_state)
        self.clock.set_state(schedule)


def _bound(getter: Any, obj: Any) -> Any:
    return lambda: getter(obj)
