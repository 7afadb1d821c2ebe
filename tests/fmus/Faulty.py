"""Test FMU that misbehaves on purpose: y = u + t, until t reaches `fault_at`, then `mode` decides.

mode 0: never fails; 1: do_step returns False (pythonfmu reports it as a failed step); 2: raises
inside do_step; 3: y becomes NaN; 4: do_step never returns (sleeps); 5: busy-loops forever in Python;
6: exit_initialization_mode never returns; 7: exit_initialization_mode raises.
"""

import time

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class Faulty(Fmi2Slave):
    #: Outputs change only in doStep: none reads an input directly (ModelStructure dependencies="").
    FEEDTHROUGH: dict = {}

    UNITS = {"u": "m", "y": "m"}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = 0
        self.fault_at = 0.0
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        self.register_variable(Real("fault_at", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output, initial=Fmi2Initial.exact))

    def exit_initialization_mode(self):
        while self.mode == 6:
            time.sleep(3600)
        if self.mode == 7:
            self.log("refusing to initialize", Fmi2Status.error)
            raise ValueError("deliberate exception in exit_initialization_mode")

    def do_step(self, current_time, step_size):
        if self.mode and current_time >= self.fault_at - 1e-12:
            self.log(f"fault mode {self.mode} at t={current_time:g}", Fmi2Status.warning)
            if self.mode == 1:
                return False
            if self.mode == 2:
                raise RuntimeError(f"deliberate exception at t={current_time:g}")
            if self.mode == 3:
                self.y = float("nan")
                return True
            if self.mode == 4:
                while True:
                    time.sleep(3600)
            if self.mode == 5:
                while True:
                    pass
        self.y = self.u + current_time + step_size
        return True
