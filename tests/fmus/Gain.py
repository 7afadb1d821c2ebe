"""Test FMU: y = gain * u + offset, computed in doStep from the input set before the call."""

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real


class Gain(Fmi2Slave):
    #: Outputs change only in doStep: none reads an input directly (ModelStructure dependencies="").
    FEEDTHROUGH: dict = {}

    UNITS = {"u": "m", "y": "m/s", "gain": "1/s"}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain = 1.0
        self.offset = 0.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("offset", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def do_step(self, current_time, step_size):
        self.y = self.gain * self.u + self.offset
        return True
