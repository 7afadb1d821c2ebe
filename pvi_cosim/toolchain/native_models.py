"""The native (C, no Python) FMUs' variables, declared once, and the C header generated from them.

`pvi_cosim/native_md.py` writes the model descriptions from the same table, so the C code and the XML
cannot disagree about value references, kinds or defaults. See docs/native.md.
"""

from __future__ import annotations

from dataclasses import dataclass

G0 = 9.80665


@dataclass(frozen=True)
class Var:
    name: str
    type: str  # Real, Integer, Boolean
    causality: str  # parameter, input, output
    start: float | int | bool | None = None  # None for a calculated output
    unit: str | None = None
    variability: str = "continuous"  # parameter: fixed or tunable; Real input/output/local: continuous
    description: str = ""
    #: a local that is the time derivative of the continuous state of this name (model exchange)
    derivative: str | None = None
    #: output: the inputs it reads directly, without a doStep (FMI `dependencies`). The C models
    #: compute their outputs in doStep, so none does.
    reads: tuple[str, ...] = ()


def _p(name: str, start: float, unit: str, description: str, *, tunable: bool = False) -> Var:
    return Var(name, "Real", "parameter", start, unit, "tunable" if tunable else "fixed", description)


def _in(name: str, unit: str, description: str) -> Var:
    return Var(name, "Real", "input", 0.0, unit, "continuous", description)


def _out(name: str, unit: str, description: str) -> Var:
    return Var(name, "Real", "output", None, unit, "continuous", description)


def _state(name: str, unit: str, description: str) -> Var:
    return Var(name, "Real", "local", None, unit, "continuous", description)


def _der(state: str, unit: str) -> Var:
    return Var(f"der({state})", "Real", "local", None, unit, "continuous", f"time derivative of {state}",
               derivative=state)


@dataclass(frozen=True)
class NativeModel:
    name: str
    source: str  # C file under fmus/native/
    description: str
    variables: tuple[Var, ...]

    @property
    def states(self) -> list[str]:
        """The continuous states, in the order of their derivatives (fmi2GetContinuousStates' order);
        a model with states has a model-exchange interface beside its co-simulation one."""
        return [v.derivative for v in self.variables if v.derivative is not None]


PLANT = NativeModel(
    "NativePviPlant", "native_pvi_plant.c",
    "One-DOF single-chamber pneumatic vibration isolator: linear or polytropic chamber, Dahl hysteresis, "
    "exact discretization or RK4 (native C; the physics of PviPlant)",
    (
        _p("mass", 87.0, "kg", "payload mass"),
        _p("A_eff", 2.518e-3, "m2", "effective piston area"),
        _p("V_0", 2.978e-4, "m3", "chamber volume at static equilibrium"),
        _p("p_0", 4.52325e5, "Pa", "static absolute chamber pressure (3.51 bar gauge)"),
        _p("R_air", 286.9, "J/(kg.K)", "gas constant of air"),
        _p("T_air", 288.1, "K", "gas temperature"),
        _p("kappa", 1.4, "1", "polytropic exponent of the linearized chamber"),
        _p("k_membrane", 23080.0, "N/m", "diaphragm stiffness (calibrated default)", tunable=True),
        _p("c_membrane", 89.0, "N.s/m", "diaphragm viscous damping (calibrated default)", tunable=True),
        _p("tau_valve", 0.005, "s", "servo-valve time constant", tunable=True),
        _p("K_valve", 1e-4, "kg/(s.V)", "servo-valve flow gain", tunable=True),
        _p("u_valve_max", 10.0, "V", "servo-valve command saturation (+/-)", tunable=True),
        _p("acc_sens", 10.0 / G0, "V/(m/s2)", "accelerometer sensitivity", tunable=True),
        _p("acc_noise_rms", 0.0, "V", "accelerometer Gaussian noise rms (MT19937 + Box-Muller)", tunable=True),
        _p("adc_range", 10.0, "V", "ADC input range (+/-)", tunable=True),
        _p("z_payload_0", 0.0, "m", "initial payload displacement (at rest, equilibrium gas mass)"),
        _p("F_hyst", 0.0, "N", "Dahl hysteresis saturation force of the diaphragm (0 = off)", tunable=True),
        _p("k_hyst", 1e5, "N/m", "Dahl hysteresis initial stiffness", tunable=True),
        _p("dt_max", 1e-4, "s", "largest RK4 substep"),
        _p("acc_noise_density", 0.0, "V2/Hz", "accelerometer white noise one-sided PSD at its output", tunable=True),
        _p("f_noise_bw", 500.0, "Hz", "bandwidth of the noise PSD (per-sample rms sqrt(PSD * bandwidth))",
           tunable=True),
        _p("f_hp_sensor", 0.0, "Hz", "IEPE coupling high-pass corner of the accelerometer (0 = off)", tunable=True),
        _p("gain_cond", 1.0, "1", "signal-conditioning gain in front of the ADC (acc_meas_V is divided back)",
           tunable=True),
        _p("adc_noise_V", 0.0, "V", "converter input noise rms at the ADC (after the gain)", tunable=True),
        _p("f_table_mode", 0.0, "Hz", "table-top structural mode seen by the accelerometer (0 = off)", tunable=True),
        _p("zeta_table_mode", 0.02, "1", "damping ratio of the table-top mode", tunable=True),
        _p("p_supply", 7.0e5, "Pa", "orifice valve: absolute supply pressure", tunable=True),
        _p("p_exhaust", 1.01325e5, "Pa", "orifice valve: absolute exhaust pressure", tunable=True),
        _p("b_crit", 0.528, "1", "orifice valve: critical pressure ratio (choked below it)", tunable=True),
        Var("polytropic_chamber", "Boolean", "parameter", False, None, "fixed",
            "true: polytropic chamber with varying volume; false: linear chamber of eq. (2)"),
        Var("solver", "Integer", "parameter", 0, None, "fixed",
            "0 auto (exact if linear, else RK4), 1 RK4, 2 exact discretization of the linear model"),
        Var("noise_seed", "Integer", "parameter", 0, None, "fixed", "seed of the accelerometer noise"),
        Var("adc_bits", "Integer", "parameter", 16, None, "tunable", "ADC resolution, 0 = no quantization"),
        Var("valve_law", "Integer", "parameter", 0, None, "tunable",
            "valve flow law: 0 flow-control q = K V; 1 orifice (supply and exhaust pressures)"),
        _in("u_valve_V", "V", "servo-valve command voltage"),
        _in("z_base", "m", "base displacement, positive upward"),
        _in("dz_base", "m/s", "base velocity"),
        _in("ddz_base", "m/s2", "base acceleration"),
        _in("F_dist", "N", "disturbance force on the payload, positive upward"),
        _out("acc_meas_V", "V", "accelerometer voltage after the ADC"),
        _out("acc_payload", "m/s2", "true payload acceleration"),
        _out("vel_payload", "m/s", "payload velocity"),
        _out("z_payload", "m", "payload displacement from static equilibrium"),
        _out("p_chamber", "Pa", "absolute chamber pressure"),
        _out("mdot_in", "kg/s", "air mass flow into the chamber"),
        _out("F_membrane", "N", "force of the diaphragm on the payload"),
        _out("m_air", "kg", "air mass in the chamber"),
        _out("z_rel", "m", "payload height above the base, z_payload - z_base (the levelling sensor's quantity)"),
        # Model exchange only (docs/model-exchange.md): the sensor chain's sample period (co-simulation samples
        # at every doStep) and the six continuous states with their derivatives.
        _p("T_sample", 1e-3, "s", "model exchange: sample period of the sensor chain and ADC (time events)"),
        _state("x_s", "m", "state: payload displacement"),
        _state("v_s", "m/s", "state: payload velocity"),
        _state("p_s", "Pa", "state: chamber pressure minus p_0"),
        _state("q_s", "kg/s", "state: valve mass flow"),
        _state("dm_s", "kg", "state: air mass minus the equilibrium mass"),
        _state("Fh_s", "N", "state: Dahl hysteresis force"),
        _der("x_s", "m/s"), _der("v_s", "m/s2"), _der("p_s", "Pa/s"), _der("q_s", "kg/s2"), _der("dm_s", "kg/s"),
        _der("Fh_s", "N/s"),
    ),
)

TDC = NativeModel(
    "NativeTdc", "native_tdc.c",
    "Time-delay control of eq. (23) with valve inversion, sampled (native C; same law as TdcController). "
    "doStep(t, h) samples acc_meas_V and its outputs are the command for [t, t+h].",
    (
        _p("M_bar_prime", 0.04, "V/(m/s3)", "TDC gain M'/K", tunable=True),
        _p("zeta_des", 1.0, "1", "damping ratio of the desired dynamics", tunable=True),
        _p("f_des", 22.0, "Hz", "natural frequency of the desired dynamics", tunable=True),
        _p("f_leak", 0.1, "Hz", "corner of the modified integration 1/(s+a)", tunable=True),
        _p("tau_valve", 0.005, "s", "valve time constant of the valve inversion", tunable=True),
        _p("acc_sens", 10.0 / G0, "V/(m/s2)", "accelerometer sensitivity", tunable=True),
        _p("u_max", 10.0, "V", "saturation of the valve command", tunable=True),
        _p("T_sample", 0.0, "s", "sample period; 0 = every doStep is a sample with L = h", tunable=True),
        Var("enabled", "Boolean", "parameter", True, None, "tunable", "false: passive, command 0"),
        Var("valve_inversion", "Boolean", "parameter", True, None, "tunable", "apply V_c = (tau s + 1) V'_c"),
        Var("jerk_delay", "Integer", "parameter", 0, None, "tunable", "0: jerk over [t_k-1, t_k]; 1: one older"),
        _in("acc_meas_V", "V", "payload accelerometer voltage"),
        _in("u_level_V", "V", "height-levelling command, added to V'_c (docs/levelling.md)"),
        _out("u_valve_V", "V", "valve command for [t, t+h]"),
        _out("H_hat_V", "V", "time-delay estimate of the net uncertainty"),
        _out("u_dyn_V", "V", "desired-dynamics term M'(-K_D a - K_P v)"),
        _out("u_prime_V", "V", "V'_c as applied (after anti-windup)"),
        _out("vel_est", "m/s", "payload velocity estimate"),
        _out("acc_est", "m/s2", "payload acceleration from the sensor"),
        _out("jerk_est", "m/s3", "payload jerk estimate"),
    ),
)

#: Native FMUs: model name -> model.
NATIVE: dict[str, NativeModel] = {m.name: m for m in (PLANT, TDC)}

#: The signal source of self-contained SSP archives (pvi_cosim/io/signal_source.py): it needs its
#: signals.csv in resources/, so it is built like the others but is not a scenario's built-in FMU.
SIGNAL_SOURCE = NativeModel(
    "PviSignalSource", "signal_source.c",
    "Replays the disturbance signals of resources/signals.csv with the table semantics (native C)",
    tuple(_out(n, u, d) for n, u, d in (
        ("F_d", "N", "disturbance force on the payload"), ("x_base", "m", "base displacement"),
        ("v_base", "m/s", "base velocity"), ("a_base", "m/s2", "base acceleration"))),
)


def _c_name(v: Var) -> str:
    name = f"der_{v.derivative}" if v.derivative is not None else v.name
    return {"Real": "R_", "Integer": "I_", "Boolean": "B_"}[v.type] + name


def _by_type(model: NativeModel, kind: str) -> list[Var]:
    return [v for v in model.variables if v.type == kind]


def value_references(model: NativeModel) -> dict[str, int]:
    """Value references: numbered from 0 per type, in table order."""
    out: dict[str, int] = {}
    for kind in ("Real", "Integer", "Boolean"):
        for i, v in enumerate(_by_type(model, kind)):
            out[v.name] = i
    return out


def header(model: NativeModel, fmi: int = 2, guid: str | None = None) -> str:
    """The generated C header: names, GUID, the FMI API header, enums of value references, start values and
    kinds per variable; for FMI 3.0 also the map from the (type-unique) value references to them."""
    kinds = {"parameter": {"fixed": "K_FIXED", "tunable": "K_TUNABLE"}, "input": "K_INPUT", "output": "K_OUTPUT",
             "local": "K_LOCAL"}

    def kind(v: Var) -> str:
        k = kinds[v.causality]
        return k[v.variability] if isinstance(k, dict) else k

    lines = [f"/* generated by pvi-cosim (pvi_cosim/toolchain/native_models.py) for {model.name}, FMI {fmi}.0; "
             "do not edit */",
             "#pragma once", ""]
    lines.append(f'#define MODEL_NAME "{model.name}"')
    if guid is not None:
        lines.append(f'#define MODEL_GUID "{guid}"')
    lines.append(f'#define FMI_COMMON "fmi{fmi}_common.h"')
    lines.append("enum { K_FIXED, K_TUNABLE, K_INPUT, K_OUTPUT, K_LOCAL };")
    if model.states:
        # the model-exchange interface: ME_NX states, in the order of the ModelStructure's derivatives
        lines.append("#define MODEL_HAS_ME 1")
        lines.append(f"#define ME_NX {len(model.states)}")
    for kind_name, ctype, suffix in (("Real", "double", "REAL"), ("Integer", "int", "INT"),
                                     ("Boolean", "int", "BOOL")):
        vs = _by_type(model, kind_name)
        names = ", ".join(_c_name(v) for v in vs)
        lines.append(f"enum {{ {names + ', ' if names else ''}N_{suffix} }};")
        starts = ", ".join(
            repr(float(v.start)) if kind_name == "Real" and v.start is not None
            else str(int(v.start)) if v.start is not None else "0.0" if kind_name == "Real" else "0"
            for v in vs) or "0"
        lines.append(f"static const {ctype} START_{suffix}[N_{suffix} + 1] = {{ {starts} }};")
        kinds_c = ", ".join(kind(v) for v in vs) or "0"
        lines.append(f"static const int KIND_{suffix}[N_{suffix} + 1] = {{ {kinds_c} }};")
        vnames = ", ".join(f'"{v.name}"' for v in vs) or '""'
        lines.append(f"static const char *const NAME_{suffix}[N_{suffix} + 1] = {{ {vnames} }};")
    if fmi == 3:
        index = value_references(model)
        letter = {"Real": "'R'", "Integer": "'I'", "Boolean": "'B'"}
        lines.append(f"#define N_VR3 {len(model.variables) + 1}")
        lines.append("static const char VR3_TYPE[N_VR3] = { 'T', "
                     + ", ".join(letter[v.type] for v in model.variables) + " };")
        lines.append("static const int VR3_INDEX[N_VR3] = { 0, "
                     + ", ".join(str(index[v.name]) for v in model.variables) + " };")
    # The first members of each model's State: the variables by value reference, then flags.
    lines.append("#define STATE_VARIABLES double r[N_REAL + 1]; int i[N_INT + 1]; int b[N_BOOL + 1]; int dirty; "
                 "int failed")
    return "\n".join(lines) + "\n"


def value_references_fmi3(model: NativeModel) -> dict[str, int]:
    """FMI 3.0 value references, unique across types: 1..N in table order (0 is `time`)."""
    return {v.name: k for k, v in enumerate(model.variables, start=1)}
