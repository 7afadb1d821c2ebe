"""A Model Exchange FMU (FMI 2.0 or 3.0) as a unit of the master: the same call surface as a
co-simulation `FmuInstance` (initialize, typed ports, do_step(t, h), close), its `do_step`
integrating the FMU's states over the communication interval with a solver (`fmi.solvers`).

Per interval [t, t + h] (FMI 2.0 section 3.1, FMI 3.0 section 3.1; docs/model-exchange.md):
- the inputs the master set at t are held over the interval (zero-order hold), so the right-hand side
  may jump at t: the solver restarts there;
- the solver steps one step at a time, never past the interval's end or the FMU's next time event;
  after every step the unit sets time and states, and calls CompletedIntegratorStep when the FMU asks
  for it (a step event when it answers enterEventMode);
- a time event (the step reached nextEventTime), a state event (an event indicator changed sign,
  located by the solver) or a step event: EnterEventMode, the event iteration
  (NewDiscreteStates / UpdateDiscreteStates until no new discrete states are needed),
  EnterContinuousTimeMode, the states read back and the solver restarted;
- an event falling on t + h is handled inside the interval, so the outputs at t + h are the values
  after it (as fmpy's simulate_fmu records them).
Discrete-time inputs may only change in event mode: a port holding one enters event mode to set it. The
solver restarts at a step's start only when an input changed.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from typing import Any

import numpy as np
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model

from pvi_cosim.core.errors import BadInput, FinishedEarly, SimulationError
from pvi_cosim.core.system import SolverOptions
from pvi_cosim.fmi.fmu import FmuInfo, FmuInstance, _raw
from pvi_cosim.fmi.solvers import CVode, FixedStep, Integrator
from pvi_cosim.fmi.typed_port import TypedPort

_PD = ctypes.POINTER(ctypes.c_double)
#: the event iteration gives up after this many rounds (an FMU that always needs new discrete states)
MAX_EVENT_ITERATIONS = 1000
DEFAULT_RTOL = 1e-6


def _close(a: float, b: float) -> bool:
    # communication points are start + k*step and event times the FMU's own doubles: equal to rounding
    return abs(a - b) <= 1e-12 * max(1.0, abs(a), abs(b))


class _InputPort:
    """A typed port holding inputs of a model-exchange unit: tells the unit when a value changed (the
    solver then restarts at the step's start) and sets discrete-time inputs in event mode, with the
    event iteration after them."""

    def __init__(self, unit: MeInstance, port: TypedPort, discrete: bool) -> None:
        self._unit, self._port, self._discrete = unit, port, discrete
        self._last = [bytes(g.values) for g in port.groups]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._port, name)

    def set(self) -> tuple[str, int] | None:
        unit, port = self._unit, self._port
        now = [bytes(g.values) for g in port.groups]
        if now == self._last:
            return port.set()
        self._last = now
        unit.inputs_changed = True
        if not (self._discrete and unit.continuous_mode):
            return port.set()
        unit.enter_event_mode()
        bad = port.set()
        if bad is None:
            unit.event_iteration()
        return bad


class MeInstance(FmuInstance):
    """An instantiated Model Exchange FMU driven by a solver; a context manager like `FmuInstance`.

    `solver`: the method (cvode, euler, rk4) and its tolerances or step (`core.system.SolverOptions`);
    euler and rk4 without `max_step` step over the first communication interval's length.
    """

    def __init__(self, info: FmuInfo, instance_name: str, *, solver: SolverOptions | None = None,
                 logging_on: bool | Sequence[str] = False, log_size: int = 200) -> None:
        self.solver_options = solver or SolverOptions()
        self.continuous_mode = False
        #: an input changed since the last step (set by the unit's input ports)
        self.inputs_changed = True
        self._integrator: Integrator | None = None
        self._next_event: float | None = None
        #: the latest time the FMU was set to (an event may land a rounding error past t + h)
        self._reached = -float("inf")
        self.events = {"time": 0, "state": 0, "step": 0}
        md = info.model_description
        if md.modelExchange is None:
            raise BadInput(f"{info.path}: FMU has no model-exchange interface: run it with interface: "
                           "co-simulation (or auto)")
        self.nx = int(md.numberOfContinuousStates)
        self.nz = int(md.numberOfEventIndicators)
        # fmpy reads FMI 2.0's completedIntegratorStepNotNeeded and 3.0's needsCompletedIntegratorStep into this
        self._needs_completed = bool(md.modelExchange.needsCompletedIntegratorStep)
        super().__init__(info, instance_name, logging_on=logging_on, log_size=log_size)

    def _instantiate(self, instance_name: str) -> None:
        md = self.info.model_description
        ident = md.modelExchange.modelIdentifier
        if self.version == "2.0":
            self._fmu = FMU2Model(guid=md.guid, unzipDirectory=self._unzipdir, modelIdentifier=ident,
                                  instanceName=instance_name)
            self._callbacks = self._make_callbacks()
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=self.logging_on)
            self._derivatives = self._fmu.getDerivatives
            self._update = self._fmu.newDiscreteStates
        else:
            self._fmu = FMU3Model(guid=md.guid, unzipDirectory=self._unzipdir, modelIdentifier=ident,
                                  instanceName=instance_name)
            self._fmu.instantiate(loggingOn=self.logging_on, logMessage=self._log3)
            self._derivatives = self._fmu.getContinuousStateDerivatives
            self._update = self._fmu.updateDiscreteStates
        self._instantiated = True

    def _bind(self) -> None:
        # no doStep in C: no fast path (the Real kernel) and no C entry point (a typed kernel)
        self.fast = None
        self.c_step = None
        n = max(self.nx, 1)
        self._x = np.zeros(n)
        self._px = self._x.ctypes.data_as(_PD)
        self._discrete_inputs = {v.name for v in self.info.variables.values()
                                 if v.causality == "input" and v.variability == "discrete"}
        # The solver's callbacks call the C functions directly (GIL kept, arguments ready), as the
        # co-simulation hot path does: fmpy's wrappers cost more than the plant's equations.
        v = f"fmi{self.version[0]}"
        der = "fmi2GetDerivatives" if self.version == "2.0" else "fmi3GetContinuousStateDerivatives"
        self._raw_calls = {name: _raw(self._fn[name]) for name in
                           (f"{v}SetTime", f"{v}SetContinuousStates", der, f"{v}GetEventIndicators")}
        self._set_time_fn = self._raw_calls[f"{v}SetTime"]
        self._set_x_fn = self._raw_calls[f"{v}SetContinuousStates"]
        self._der_fn = self._raw_calls[der]
        self._ind_fn = self._raw_calls[f"{v}GetEventIndicators"]
        self._nx_arg = ctypes.c_size_t(self.nx)
        self._nz_arg = ctypes.c_size_t(self.nz)
        self._t_arg = ctypes.c_double()

    # -- the OdeModel the integrators call -------------------------------------------------------

    def _raw_check(self, name: str, status: int) -> None:
        if status > 1:
            raise self.fail(name, status)

    def set_time(self, t: float) -> None:
        self._t_arg.value = t
        status = self._set_time_fn(self._c_obj, self._t_arg)
        if status > 1:
            self._raw_check(f"fmi{self.version[0]}SetTime({t:.9g})", status)

    def rhs(self, t: float, x: _PD, dx: _PD) -> None:
        c, n = self._c_obj, self._nx_arg
        self._t_arg.value = t
        worst = max(self._set_time_fn(c, self._t_arg), self._set_x_fn(c, x, n), self._der_fn(c, dx, n))
        if worst > 1:
            self.time = t
            self._raw_check(f"evaluating the derivatives at t = {t:.9g} s", worst)

    def indicators(self, t: float, x: _PD, z: _PD) -> None:
        c = self._c_obj
        self._t_arg.value = t
        worst = self._set_time_fn(c, self._t_arg)
        if self.nx:
            worst = max(worst, self._set_x_fn(c, x, self._nx_arg))
        worst = max(worst, self._ind_fn(c, z, self._nz_arg))
        if worst > 1:
            self.time = t
            self._raw_check(f"evaluating the event indicators at t = {t:.9g} s", worst)

    # -- initialization --------------------------------------------------------------------------

    def initialize(self, start: float, stop: float | None, parameters: dict[str, Any],
                   inputs: dict[str, Any] | None = None, tolerance: float | None = None) -> None:
        """As the co-simulation instance (experiment, parameters, initialization mode with the inputs at
        `start`), then the initial event iteration, continuous-time mode and the solver."""
        rtol = self.solver_options.rtol or tolerance or self.info.default_tolerance or DEFAULT_RTOL
        super().initialize(start, stop, parameters, inputs, tolerance=rtol)
        self._rtol = rtol
        self.event_iteration(initial=True)
        self._call("reading the continuous states", self._read_states)
        self._integrator = self._make_integrator(start)

    def _make_integrator(self, start: float) -> Integrator | None:
        if self.nx == 0:
            return None  # time and event indicators only: nothing to integrate
        opts = self.solver_options
        x0 = self._x[: self.nx].copy()
        if opts.method == "cvode":
            nominals = np.ones(self.nx)
            self._call(f"fmi{self.version[0]}GetNominalsOfContinuousStates", self._fmu.getNominalsOfContinuousStates,
                       nominals.ctypes.data_as(_PD), self.nx)
            return CVode(self, start, x0, self._rtol, opts.atol, nominals, opts.max_step, self.name,
                         one_step=self._needs_completed)
        return FixedStep(self, opts.method, opts.max_step, start, x0)

    def _read_states(self) -> None:
        if self.nx:
            self._fmu.getContinuousStates(self._px, self.nx)

    # -- events ----------------------------------------------------------------------------------

    def _terminated(self, what: str) -> FinishedEarly:
        # terminateSimulation is the FMU ending the run as the standard lets it: not a failure
        return FinishedEarly(f"{self.name}: {what} set terminateSimulation: the FMU ended the simulation "
                             f"after t = {self.time:.6g} s", component=self.name, time=self.time,
                             log=list(self.log))

    def enter_event_mode(self) -> None:
        self._call(f"fmi{self.version[0]}EnterEventMode", self._fmu.enterEventMode)
        self.continuous_mode = False

    def event_iteration(self, initial: bool = False) -> None:
        """Update the discrete states until the FMU needs no more, then enter continuous-time mode and
        restart the solver on the (possibly re-initialized) states."""
        what = f"fmi{self.version[0]}{'NewDiscreteStates' if self.version == '2.0' else 'UpdateDiscreteStates'}"
        for _ in range(MAX_EVENT_ITERATIONS):
            needed, terminate, _nominals, _values, defined, next_time = self._call(what, self._update)
            if terminate:
                raise self._terminated(what)
            if not needed:
                break
        else:
            raise self.fail(f"{what}: the event iteration did not converge in {MAX_EVENT_ITERATIONS} rounds")
        self._next_event = float(next_time) if defined else None
        self._call(f"fmi{self.version[0]}EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        self.continuous_mode = True
        if not initial and self._integrator is not None:
            self._call("reading the continuous states", self._read_states)
            self._integrator.reset(self.time, self._x[: self.nx])

    def _event(self, kind: str) -> None:
        self.events[kind] += 1
        self.enter_event_mode()
        self.event_iteration()

    # -- the step ----------------------------------------------------------------------------------

    def typed_port(self, names: Sequence[str]) -> TypedPort:
        port = super().typed_port(names)
        inputs = [n for n in names if self.info.variable(n).causality == "input"]
        if inputs:
            return _InputPort(self, port, bool(self._discrete_inputs.intersection(inputs)))  # type: ignore[return-value]
        return port

    def do_step(self, t: float, h: float) -> None:
        """Integrate over [t, t + h] with the inputs as set, handling every event inside it."""
        self.time = t
        self.in_step = True
        try:
            self._call(f"integrating from t = {t:.6g} s", self._integrate, t, t + h)
        finally:
            self.in_step = False
        self.time = t + h

    def _integrate(self, t: float, t_end: float) -> None:
        integ, fmu = self._integrator, self._fmu
        # An event a rounding error past the last t_end was handled at its own time: never set time back.
        time = max(t, self._reached)
        if integ is not None and self.inputs_changed:
            # inputs are held over the interval (zero-order hold): the right-hand side jumped at t
            self._read_states()
            integ.reset(time, self._x[: self.nx])
        self.inputs_changed = False
        if isinstance(integ, FixedStep) and integ.h is None:
            integ.h = t_end - t  # no max_step: one step per communication interval
        while True:
            due = self._next_event
            if due is not None and (due < time or _close(due, time)):
                self._time_event(time)  # due now (at the start time, or an FMU's event at t itself)
                continue
            if time >= t_end or _close(time, t_end):
                break
            # the FMU sees its own event time exactly, even when it is t_end give or take a rounding
            target = due if due is not None and (due < t_end or _close(due, t_end)) else t_end
            state_event = False
            if integ is None:
                time = target
                self.set_time(time)
                if self.nz:
                    state_event = self._indicators_crossed(time)
            else:
                state_event = integ.advance(target)
                time = integ.t
                self._x[: self.nx] = integ.x
                self.set_time(time)
                self._raw_check("fmi2SetContinuousStates" if self.version == "2.0" else "fmi3SetContinuousStates",
                                self._set_x_fn(self._c_obj, self._px, self._nx_arg))
            self.time = self._reached = time
            step_event = False
            if self._needs_completed:
                step_event, terminate = fmu.completedIntegratorStep(True)
                if terminate:
                    raise self._terminated(f"fmi{self.version[0]}CompletedIntegratorStep")
            if due is not None and time == due:
                self._time_event(time)
            elif state_event:
                self._event("state")
            elif step_event:
                self._event("step")
        if self._reached < t_end:
            self.set_time(t_end)
            self._reached = t_end

    def _time_event(self, time: float) -> None:
        due = self._next_event
        self._event("time")
        if self._next_event is not None and self._next_event <= (due or time):
            raise self.fail(f"the FMU's next time event is t = {self._next_event!r} s again after the time event "
                            f"at t = {time!r} s: it does not advance")

    def _indicators_crossed(self, time: float) -> bool:
        """Without states, an indicator can only change with time: compare before and after."""
        z = np.zeros(self.nz)
        before = getattr(self, "_z_last", None)
        self._fmu.getEventIndicators(z.ctypes.data_as(_PD), self.nz)
        self._z_last = z
        return before is not None and bool(np.any((before > 0) != (z > 0)))

    # -- state and tear-down -----------------------------------------------------------------------

    def set_state(self, state: Any) -> None:
        super().set_state(state)
        if self._integrator is not None:
            self._call("reading the continuous states", self._read_states)
            self._integrator.reset(self.time, self._x[: self.nx])

    def close(self) -> None:
        integ, self._integrator = getattr(self, "_integrator", None), None
        if integ is not None:
            integ.close()
        super().close()


def check_solver(options: SolverOptions, where: str) -> None:
    """BadInput naming `where` for solver options that cannot work."""
    from pvi_cosim.core.system import SOLVER_METHODS

    if options.method not in SOLVER_METHODS:
        raise BadInput(f"{where}.method: {options.method!r} is not a solver (use one of {', '.join(SOLVER_METHODS)})")
    for key in ("rtol", "atol", "max_step"):
        value = getattr(options, key)
        if value is not None and not (value > 0 and np.isfinite(value)):
            raise BadInput(f"{where}.{key}: {value!r} must be a finite number > 0")


__all__ = ["MAX_EVENT_ITERATIONS", "MeInstance", "SimulationError", "check_solver"]
