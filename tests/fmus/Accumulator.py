"""Test FMU: x(t+h) = x(t) + h * u(t) (forward Euler), plus an input that is added once per step.

`fail_at` >= 0 makes doStep return an error (with a logged message) once t reaches it.
"""

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class Accumulator(Fmi2Slave):
    #: Outputs change only in doStep: none reads an input directly (ModelStructure dependencies="").
    FEEDTHROUGH: dict = {}

    UNITS = {"u": "m/s", "x": "m", "x0": "m", "kick": "m"}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x0 = 0.0
        self.u = 0.0
        self.kick = 0.0
        self.x = 0.0
        self.fail_at = -1.0
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("fail_at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("kick", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        if self.fail_at >= 0 and current_time >= self.fail_at - 1e-12:
            self.log(f"deliberate failure at t={current_time}", Fmi2Status.error)
            return False
        self.x = self.x + step_size * self.u + self.kick
        return True
