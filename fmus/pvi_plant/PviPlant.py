"""PviPlant: FMI 2.0 co-simulation FMU of a one-DOF single-chamber pneumatic vibration isolator.

The physics lives in the stdlib-only module `pvi_plant_model` packed beside this script; this
class maps FMI variables onto it. Variable names follow docs/interfaces.md; see docs/plant.md.
"""

from __future__ import annotations

from fast_reals import FastReals
from pvi_plant_model import DEFAULTS, INPUT_NAMES, PlantError, PlantModel
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real

_FIXED, _TUNABLE = Fmi2Variability.fixed, Fmi2Variability.tunable

# name -> (unit or type tag, variability, description)
PARAMETERS = {
    "m_p": ("kg", _FIXED, "payload mass"),
    "A_p": ("m2", _FIXED, "effective piston area (piston and diaphragm)"),
    "V_t": ("m3", _FIXED, "chamber volume at static equilibrium"),
    "P0": ("Pa", _FIXED, "static (absolute) chamber pressure at equilibrium"),
    "R_gas": ("J/(kg.K)", _FIXED, "gas constant of air"),
    "T_gas": ("K", _FIXED, "gas temperature"),
    "n_poly": ("1", _FIXED, "polytropic exponent (1.4 adiabatic, 1 isothermal)"),
    "nonlinear_chamber": (bool, _FIXED, "true: polytropic chamber with varying volume; false: eq. (2)"),
    "k_d": ("N/m", _TUNABLE, "diaphragm stiffness (default fitted to the paper's passive figures)"),
    "c_d": ("N.s/m", _TUNABLE, "diaphragm viscous damping (default fitted to the paper's passive figures)"),
    "hyst_force": ("N", _TUNABLE, "Dahl hysteresis saturation force of the diaphragm (0 = off)"),
    "hyst_stiffness": ("N/m", _TUNABLE, "Dahl hysteresis initial stiffness"),
    "valve_tau": ("s", _TUNABLE, "servo-valve time constant"),
    "valve_K": ("kg/(s.V)", _TUNABLE, "servo-valve flow gain"),
    "valve_limit": ("V", _TUNABLE, "servo-valve command saturation (+/-)"),
    "valve_model": (int, _TUNABLE, "valve flow law: 0 flow-control q = K V; 1 orifice (supply/exhaust pressures)"),
    "supply_pressure": ("Pa", _TUNABLE, "orifice valve: absolute supply pressure"),
    "exhaust_pressure": ("Pa", _TUNABLE, "orifice valve: absolute exhaust pressure"),
    "critical_ratio": ("1", _TUNABLE, "orifice valve: critical pressure ratio b (choked below it)"),
    "sensor_sensitivity": ("V/(m/s2)", _TUNABLE, "accelerometer sensitivity"),
    "sensor_noise_rms": ("V", _TUNABLE, "accelerometer Gaussian noise rms per sample (adds to the PSD part)"),
    "sensor_noise_psd": ("V2/Hz", _TUNABLE, "accelerometer white noise one-sided PSD at its output"),
    "noise_bandwidth": ("Hz", _TUNABLE, "bandwidth of the white noise PSD (per-sample rms = sqrt(psd*bw))"),
    "sensor_hp_hz": ("Hz", _TUNABLE, "IEPE coupling high-pass corner of the accelerometer (0 = off)"),
    "conditioning_gain": ("1", _TUNABLE, "signal-conditioning gain in front of the ADC (acc_sensor is divided back)"),
    "adc_noise_rms": ("V", _TUNABLE, "converter input noise rms at the ADC (after the gain)"),
    "noise_seed": (int, _FIXED, "seed of the accelerometer and converter noise generator"),
    "adc_bits": (int, _TUNABLE, "ADC resolution in bits over +/-adc_range (0 = no quantization)"),
    "adc_range": ("V", _TUNABLE, "ADC input range (+/-), the conditioned voltage is clipped to it"),
    "mode_hz": ("Hz", _TUNABLE, "table-top structural mode seen by the accelerometer (0 = off)"),
    "mode_zeta": ("1", _TUNABLE, "damping ratio of the table-top mode"),
    "max_substep": ("s", _FIXED, "largest RK4 substep"),
    "integrator": (int, _FIXED, "0 auto (exact if linear, else RK4), 1 RK4, 2 exact discretization"),
    "x_p0": ("m", _FIXED, "initial payload displacement (at rest, equilibrium gas mass)"),
}

INPUTS = {
    "V_valve": ("V", "servo-valve command voltage (saturated at +/-valve_limit)"),
    "x_base": ("m", "base (ground) displacement"),
    "v_base": ("m/s", "base velocity"),
    "a_base": ("m/s2", "base acceleration"),
    "F_d": ("N", "direct disturbance force on the payload"),
}

_M_GAS0 = DEFAULTS["P0"] * DEFAULTS["V_t"] / (DEFAULTS["R_gas"] * DEFAULTS["T_gas"])

# name -> (unit, start, description)
OUTPUTS = {
    "acc_sensor": ("V", 0.0, "payload accelerometer voltage (sensitivity, noise, ADC)"),
    "a_p": ("m/s2", 0.0, "true payload acceleration"),
    "v_p": ("m/s", 0.0, "payload velocity"),
    "x_p": ("m", 0.0, "payload displacement from static equilibrium"),
    "x_rel": ("m", 0.0, "payload height above the base, x_p - x_base (the levelling sensor's quantity)"),
    "P_chamber": ("Pa", DEFAULTS["P0"], "absolute chamber pressure"),
    "mdot": ("kg/s", 0.0, "air mass flow into the chamber"),
    "F_diaphragm": ("N", 0.0, "force of the diaphragm on the payload"),
    "m_gas": ("kg", _M_GAS0, "air mass in the chamber"),
}


class PviPlant(FastReals, Fmi2Slave):
    """One-DOF single-chamber pneumatic vibration isolator (paper eqs. (1)-(2)), positive upward."""

    #: Outputs change only in doStep: none reads an input directly (ModelStructure dependencies="").
    FEEDTHROUGH: dict = {}

    description = "One-DOF single-chamber pneumatic vibration isolator plant (pvi-cosim)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)

    UNITS = {
        **{k: u for k, (u, _v, _d) in PARAMETERS.items() if isinstance(u, str)},
        **{k: u for k, (u, _d) in INPUTS.items()},
        **{k: u for k, (u, _s, _d) in OUTPUTS.items()},
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model = PlantModel()
        self._dirty = False
        self._error: str | None = None
        for name, (kind, variability, desc) in PARAMETERS.items():
            value = DEFAULTS[name]
            setattr(self, name, value)
            cls = Boolean if kind is bool else Integer if kind is int else Real
            self.register_variable(
                cls(
                    name,
                    causality=Fmi2Causality.parameter,
                    variability=variability,
                    description=desc,
                    setter=self._param_setter(name),
                )
            )
        for name, (_unit, desc) in INPUTS.items():
            setattr(self, name, 0.0)
            var = Real(name, causality=Fmi2Causality.input, description=desc)
            self.register_variable(var)
            self.fast_set(var.value_reference, self, name)
            self.fast_get(var.value_reference, self, name)
        model = self.model
        for name, (_unit, start, desc) in OUTPUTS.items():
            var = Real(
                name,
                causality=Fmi2Causality.output,
                initial=Fmi2Initial.exact,
                start=start,
                description=desc,
                getter=_model_getter(model, name),
            )
            self.register_variable(var)
            self.fast_get(var.value_reference, model, name)

    def _param_setter(self, name):
        def setter(value):
            setattr(self, name, value)
            self._dirty = True

        return setter

    def _params(self) -> dict:
        return {name: getattr(self, name) for name in PARAMETERS}

    def _inputs(self) -> tuple:
        return (self.V_valve, self.x_base, self.v_base, self.a_base, self.F_d)

    def _configure(self) -> bool:
        try:
            self.model.configure(self._params())
        except ValueError as exc:
            self._error = str(exc)
            self.log(self._error, Fmi2Status.error)
            return False
        self._dirty = False
        self._error = None
        return True

    def exit_initialization_mode(self):
        if self._configure():
            try:
                self.model.reset(self._inputs())
            except PlantError as exc:
                self._error = str(exc)
                self.log(self._error, Fmi2Status.error)
        if self._error is not None:
            # pythonfmu turns the exception into an fmi2Error status of fmi2ExitInitializationMode.
            raise ValueError(self._error)

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._dirty and not self._configure():
            return False
        if self._error is not None:
            self.log(f"cannot step: {self._error}", Fmi2Status.error)
            return False
        try:
            inputs = (self.V_valve, self.x_base, self.v_base, self.a_base, self.F_d)
            self.model.step(current_time, step_size, inputs)
        except PlantError as exc:
            self._error = str(exc)
            self.log(self._error, Fmi2Status.error)
            return False
        return True

    # State get/set: the registered variables plus the model's internal state and RNG state.
    def _get_fmu_state(self) -> dict:
        return {
            "parameters": self._params(),
            "inputs": list(self._inputs()),
            "model": self.model.get_state(),
            "error": self._error,
        }

    def _set_fmu_state(self, state: dict) -> None:
        for name, value in state["parameters"].items():
            setattr(self, name, value)
        for name, value in zip(INPUT_NAMES, state["inputs"], strict=True):
            setattr(self, name, float(value))
        self._configure()
        self.model.set_state(state["model"])
        self._error = state["error"]


def _model_getter(model, name):
    def getter():
        return getattr(model, name)

    return getter
