"""Build the native (C, no Python) FMUs of `fmus/native/` with gcc, cached by a hash of their sources.

Each model's variables are declared once, in `MODELS` below: the build writes both the
modelDescription.xml and a C header (`<model>_vars.h`: value-reference enums and start values)
from the same table, so the C code and the XML cannot disagree about value references or defaults.
The FMUs are what a vendor tool would export: FMI 2.0 co-simulation, binaries/linux64/<id>.so,
variable names of their own (the scenario maps them onto the roles). See docs/native.md.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.units import UNITS
from pvi_cosim.toolchain.build import FMU_SOURCES, cached_build

NATIVE_SOURCES = FMU_SOURCES / "native"

# Bump when the generated files or compiler flags change, so cached FMUs are rebuilt.
_RECIPE = "1"
# -ffp-contract=off: no fused multiply-add, so the C arithmetic rounds like the Python reference.
CFLAGS = ["-std=c99", "-O2", "-shared", "-fPIC", "-ffp-contract=off", "-fvisibility=default", "-Wall", "-Wextra"]

G0 = 9.80665


@dataclass(frozen=True)
class Var:
    name: str
    type: str  # Real, Integer, Boolean
    causality: str  # parameter, input, output
    start: float | int | bool | None = None  # None for a calculated output
    unit: str | None = None
    variability: str = "continuous"  # parameter: fixed or tunable; Real input/output: continuous
    description: str = ""


def _p(name: str, start: float, unit: str, description: str, *, tunable: bool = False) -> Var:
    return Var(name, "Real", "parameter", start, unit, "tunable" if tunable else "fixed", description)


def _in(name: str, unit: str, description: str) -> Var:
    return Var(name, "Real", "input", 0.0, unit, "continuous", description)


def _out(name: str, unit: str, description: str) -> Var:
    return Var(name, "Real", "output", None, unit, "continuous", description)


@dataclass(frozen=True)
class NativeModel:
    name: str
    source: str  # C file under fmus/native/
    description: str
    variables: tuple[Var, ...]


PLANT = NativeModel(
    "NativePviPlant", "native_pvi_plant.c",
    "One-DOF single-chamber pneumatic vibration isolator, linear chamber of eq. (2), exact discretization "
    "(native C; same physics as PviPlant with its linear model)",
    (
        _p("mass", 87.0, "kg", "payload mass"),
        _p("A_eff", 2.518e-3, "m2", "effective piston area"),
        _p("V_0", 2.978e-4, "m3", "chamber volume at static equilibrium"),
        _p("p_0", 3.51e5, "Pa", "static absolute chamber pressure"),
        _p("R_air", 286.9, "J/(kg.K)", "gas constant of air"),
        _p("T_air", 288.1, "K", "gas temperature"),
        _p("kappa", 1.4, "1", "polytropic exponent of the linearized chamber"),
        _p("k_membrane", 26100.0, "N/m", "diaphragm stiffness (calibrated default)", tunable=True),
        _p("c_membrane", 89.0, "N.s/m", "diaphragm viscous damping (calibrated default)", tunable=True),
        _p("tau_valve", 0.005, "s", "servo-valve time constant", tunable=True),
        _p("K_valve", 1e-4, "kg/(s.V)", "servo-valve flow gain", tunable=True),
        _p("u_valve_max", 10.0, "V", "servo-valve command saturation (+/-)", tunable=True),
        _p("acc_sens", 10.0 / G0, "V/(m/s2)", "accelerometer sensitivity", tunable=True),
        _p("acc_noise_rms", 0.0, "V", "accelerometer Gaussian noise rms (MT19937 + Box-Muller)", tunable=True),
        _p("adc_range", 10.0, "V", "ADC input range (+/-)", tunable=True),
        _p("z_payload_0", 0.0, "m", "initial payload displacement (at rest, equilibrium gas mass)"),
        Var("noise_seed", "Integer", "parameter", 0, None, "fixed", "seed of the accelerometer noise"),
        Var("adc_bits", "Integer", "parameter", 16, None, "tunable", "ADC resolution, 0 = no quantization"),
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


def _c_name(v: Var) -> str:
    return {"Real": "R_", "Integer": "I_", "Boolean": "B_"}[v.type] + v.name


def _by_type(model: NativeModel, kind: str) -> list[Var]:
    return [v for v in model.variables if v.type == kind]


def value_references(model: NativeModel) -> dict[str, int]:
    """Value references: numbered from 0 per type, in table order."""
    out: dict[str, int] = {}
    for kind in ("Real", "Integer", "Boolean"):
        for i, v in enumerate(_by_type(model, kind)):
            out[v.name] = i
    return out


def header(model: NativeModel) -> str:
    """The generated C header: enums of value references, start values and kinds per variable."""
    kinds = {"parameter": {"fixed": "K_FIXED", "tunable": "K_TUNABLE"}, "input": "K_INPUT", "output": "K_OUTPUT"}

    def kind(v: Var) -> str:
        k = kinds[v.causality]
        return k[v.variability] if isinstance(k, dict) else k

    lines = [f"/* generated by pvi_cosim/native.py for {model.name}; do not edit */", "#pragma once", ""]
    lines.append(f'#define MODEL_NAME "{model.name}"')
    lines.append("enum { K_FIXED, K_TUNABLE, K_INPUT, K_OUTPUT };")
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
    # The first members of each model's State: the variables by value reference, then flags.
    lines.append("#define STATE_VARIABLES double r[N_REAL + 1]; int i[N_INT + 1]; int b[N_BOOL + 1]; int dirty; "
                 "int failed")
    return "\n".join(lines) + "\n"


def model_description(model: NativeModel, guid: str) -> bytes:
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model.name, "guid": guid, "description": model.description,
        "generationTool": "pvi-cosim native build (gcc)", "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0",
    })
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model.name, "canHandleVariableCommunicationStepSize": "true",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true", "canNotUseMemoryManagementFunctions": "true",
    })
    used = []
    for v in model.variables:
        if v.unit and v.unit not in used:
            used.append(v.unit)
    defs = ET.SubElement(root, "UnitDefinitions")
    for unit in used:
        u = ET.SubElement(defs, "Unit", name=unit)
        ET.SubElement(u, "BaseUnit", {k: str(val) for k, val in UNITS[unit].items() if val != 0})
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", name="logStatusError")
    ET.SubElement(cats, "Category", name="logStatusWarning")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0", stepSize="0.001")
    mv = ET.SubElement(root, "ModelVariables")
    vrs = value_references(model)
    outputs = []
    for index, v in enumerate(model.variables, start=1):
        attrs = {"name": v.name, "valueReference": str(vrs[v.name]), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.type != "Real" and v.variability == "continuous":
            attrs["variability"] = "discrete"
        if v.causality == "output":
            attrs["initial"] = "calculated"
            outputs.append(index)
        elif v.causality == "parameter":
            attrs["initial"] = "exact"
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs: dict[str, str] = {}
        if v.start is not None:
            tattrs["start"] = ("true" if v.start else "false") if v.type == "Boolean" else \
                repr(float(v.start)) if v.type == "Real" else str(int(v.start))
        if v.unit:
            tattrs["unit"] = v.unit
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    out_el = ET.SubElement(ms, "Outputs")
    init_el = ET.SubElement(ms, "InitialUnknowns")
    for index in outputs:
        ET.SubElement(out_el, "Unknown", index=str(index))
        ET.SubElement(init_el, "Unknown", index=str(index))
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def compiler() -> str | None:
    """The C compiler: $CC, else gcc on PATH."""
    return os.environ.get("CC") or shutil.which("gcc")


def fmi_headers() -> Path:
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def source_files(name: str) -> list[Path]:
    model = NATIVE[name]
    return [NATIVE_SOURCES / model.source, NATIVE_SOURCES / "fmi2_common.h"]


def source_hash(name: str) -> str:
    digest = hashlib.sha256()
    digest.update(f"{_RECIPE}:{' '.join(CFLAGS)}:{sys.platform}".encode())
    digest.update(header(NATIVE[name]).encode())
    for path in source_files(name):
        if not path.is_file():
            raise BadInput(f"{path}: C source of native FMU {name!r} is missing")
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update((fmi_headers() / "fmi2Functions.h").read_bytes())
    return digest.hexdigest()


def build_native_fmu(name: str, out_dir: Path | None = None, *, force: bool = False) -> Path:
    """Compile native FMU `name` into `<out_dir>/<name>.fmu` unless an up-to-date one is there."""
    if name not in NATIVE:
        raise BadInput(f"unknown native FMU {name!r}; native FMUs are {', '.join(sorted(NATIVE))}")
    if not sys.platform.startswith("linux"):
        raise BadInput(f"native FMU {name}: the build makes binaries/linux64 only, not {sys.platform}")
    wanted = source_hash(name)
    return cached_build(name, wanted, lambda target: _compile(NATIVE[name], target, wanted), out_dir, force=force)


def _compile(model: NativeModel, target: Path, digest: str) -> None:
    cc = compiler()
    if cc is None:
        raise BadInput(f"native FMU {model.name}: no C compiler (install gcc or set CC)")
    guid = "{" + str(uuid.UUID(digest[:32])) + "}"
    with tempfile.TemporaryDirectory(prefix=f"pvi-native-{model.name}-") as tmp:
        gen = Path(tmp)
        (gen / f"{model.name}_vars.h").write_text(header(model))
        so = gen / f"{model.name}.so"
        cmd = [cc, *CFLAGS, f"-I{fmi_headers()}", f"-I{gen}", f"-I{NATIVE_SOURCES}",
               f'-DMODEL_GUID="{guid}"', f'-DVARS_HEADER="{model.name}_vars.h"',
               "-o", str(so), str(NATIVE_SOURCES / model.source), "-lm"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0:
            errors = [line for line in done.stderr.splitlines() if "error" in line] or done.stderr.splitlines()[-1:]
            raise BadInput(f"native FMU {model.name}: {cc} failed: {errors[0] if errors else done.returncode}")
        target.parent.mkdir(parents=True, exist_ok=True)
        partial = target.parent / f".{target.name}.partial"
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description(model, guid))
            z.write(so, f"binaries/linux64/{model.name}.so")
            for src in source_files(model.name):
                z.write(src, f"sources/{src.name}")
            z.writestr(f"sources/{model.name}_vars.h", header(model))
        os.replace(partial, target)


def build_native(out_dir: Path | None = None, *, force: bool = False) -> dict[str, Path]:
    """Build every native FMU; returns model name -> FMU path."""
    return {name: build_native_fmu(name, out_dir, force=force) for name in NATIVE}


def native_path(name: str) -> Path:
    """Path of native FMU `name`, building it on first use."""
    return build_native_fmu(name)
