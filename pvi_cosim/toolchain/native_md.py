"""The native FMUs' XML: FMI 2.0 and 3.0 model descriptions and FMI 3.0's buildDescription.xml.

Written from the variable table of `native_models`, like the C header. See docs/native.md.
"""

from __future__ import annotations

from xml.etree import ElementTree as ET

from pvi_cosim.core.units import UNITS
from pvi_cosim.toolchain.native_models import NativeModel, value_references, value_references_fmi3


def model_description(model: NativeModel, guid: str) -> bytes:
    """FMI 2.0 modelDescription.xml; <SourceFiles> lists the C file that `sources/` compiles from."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model.name, "guid": guid, "description": model.description,
        "generationTool": "pvi-cosim native build (gcc)", "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0",
    })
    cs = ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model.name, "canHandleVariableCommunicationStepSize": "true",
        "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true", "canNotUseMemoryManagementFunctions": "true",
    })
    ET.SubElement(ET.SubElement(cs, "SourceFiles"), "File", name=model.source)
    if model.states:
        # both interfaces in one FMU: the same C model, integrated by the importer (docs/model-exchange.md)
        me = ET.Element("ModelExchange", {
            "modelIdentifier": model.name, "completedIntegratorStepNotNeeded": "true",
            "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
            "canNotUseMemoryManagementFunctions": "true",
        })
        ET.SubElement(ET.SubElement(me, "SourceFiles"), "File", name=model.source)
        root.insert(0, me)
    _common_sections(root, model, [])
    mv = ET.SubElement(root, "ModelVariables")
    vrs = value_references(model)
    index_of = {v.name: i for i, v in enumerate(model.variables, start=1)}
    outputs, initial, derivatives = [], [], []
    for index, v in enumerate(model.variables, start=1):
        attrs = {"name": v.name, "valueReference": str(vrs[v.name]), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.type != "Real" and v.variability == "continuous":
            attrs["variability"] = "discrete"
        if v.name == "acc_meas_V" and model.states:
            attrs["variability"] = "discrete"  # sampled at time events (a piecewise-constant output)
        if v.causality == "output":
            attrs["initial"] = "calculated"
            outputs.append(index)
            initial.append(index)
        elif v.causality == "parameter":
            attrs["initial"] = "exact"
        elif v.causality == "local":
            attrs["initial"] = "calculated" if v.derivative is None else None
            if v.derivative is not None:
                derivatives.append(index)
            initial.append(index)
        sv = ET.SubElement(mv, "ScalarVariable", {k: a for k, a in attrs.items() if a is not None})
        tattrs: dict[str, str] = {}
        if v.start is not None:
            tattrs["start"] = ("true" if v.start else "false") if v.type == "Boolean" else \
                repr(float(v.start)) if v.type == "Real" else str(int(v.start))
        if v.unit:
            tattrs["unit"] = v.unit
        if v.derivative is not None:
            tattrs["derivative"] = str(index_of[v.derivative])
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    out_el = ET.SubElement(ms, "Outputs")
    position = {v.name: i for i, v in enumerate(model.variables, start=1)}
    for index in outputs:
        # dependencies="" says what OMSimulator needs to see no algebraic loop; InitialUnknowns keep the
        # default (all), since exitInitializationMode computes the outputs from the inputs.
        reads = model.variables[index - 1].reads
        ET.SubElement(out_el, "Unknown", index=str(index), dependencies=" ".join(str(position[r]) for r in reads))
    if derivatives:
        der_el = ET.SubElement(ms, "Derivatives")
        for index in derivatives:
            ET.SubElement(der_el, "Unknown", index=str(index))
    init_el = ET.SubElement(ms, "InitialUnknowns")
    for index in sorted(initial):
        ET.SubElement(init_el, "Unknown", index=str(index))
    return _xml(root)


def _units(model: NativeModel, extra: list[str]) -> list[str]:
    used = list(extra)
    for v in model.variables:
        if v.unit and v.unit not in used:
            used.append(v.unit)
    return used


def _common_sections(root: ET.Element, model: NativeModel, extra_units: list[str]) -> None:
    """UnitDefinitions, LogCategories and DefaultExperiment: the same in FMI 2.0 and 3.0."""
    defs = ET.SubElement(root, "UnitDefinitions")
    for unit in _units(model, extra_units):
        u = ET.SubElement(defs, "Unit", name=unit)
        ET.SubElement(u, "BaseUnit", {k: str(val) for k, val in UNITS[unit].items() if val != 0})
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", name="logStatusError")
    ET.SubElement(cats, "Category", name="logStatusWarning")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="10.0", stepSize="0.001")


def _xml(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


_FMI3_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def model_description_fmi3(model: NativeModel, token: str) -> bytes:
    """FMI 3.0 modelDescription.xml: the same variables as Float64/Int32/Boolean, value references unique
    across types (`value_references_fmi3`), the independent variable `time` first."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": model.name, "instantiationToken": token, "description": model.description,
        "generationTool": "pvi-cosim native build (gcc)", "variableNamingConvention": "flat",
    })
    if model.states:
        ET.SubElement(root, "ModelExchange", {
            "modelIdentifier": model.name, "needsCompletedIntegratorStep": "false",
            "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
        })
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model.name, "canHandleVariableCommunicationStepSize": "true",
        "canGetAndSetFMUState": "true", "canSerializeFMUState": "true", "hasEventMode": "false",
    })
    _common_sections(root, model, ["s"])
    mv = ET.SubElement(root, "ModelVariables")
    ET.SubElement(mv, "Float64", {"name": "time", "valueReference": "0", "causality": "independent",
                                  "variability": "continuous", "unit": "s", "description": "simulation time"})
    vrs = value_references_fmi3(model)
    outputs, initial, derivatives = [], [], []
    for v in model.variables:
        attrs = {"name": v.name, "valueReference": str(vrs[v.name]), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.type != "Real" and v.variability == "continuous":
            attrs["variability"] = "discrete"
        if v.name == "acc_meas_V" and model.states:
            attrs["variability"] = "discrete"  # sampled at time events (a piecewise-constant output)
        if v.causality == "output":
            attrs["initial"] = "calculated"
            outputs.append(vrs[v.name])
            initial.append(vrs[v.name])
        elif v.causality == "parameter":
            attrs["initial"] = "exact"
        elif v.causality == "local":
            if v.derivative is None:
                attrs["initial"] = "calculated"
            else:
                derivatives.append(vrs[v.name])
            initial.append(vrs[v.name])
        if v.start is not None:
            attrs["start"] = ("true" if v.start else "false") if v.type == "Boolean" else \
                repr(float(v.start)) if v.type == "Real" else str(int(v.start))
        if v.unit:
            attrs["unit"] = v.unit
        if v.derivative is not None:
            attrs["derivative"] = str(vrs[v.derivative])
        ET.SubElement(mv, _FMI3_TYPE[v.type], attrs)
    ms = ET.SubElement(root, "ModelStructure")
    reads = {vrs[v.name]: v.reads for v in model.variables}
    for vr in outputs:
        ET.SubElement(ms, "Output", valueReference=str(vr), dependencies=" ".join(str(vrs[r]) for r in reads[vr]))
    for vr in derivatives:
        ET.SubElement(ms, "ContinuousStateDerivative", valueReference=str(vr))
    for vr in sorted(initial):
        ET.SubElement(ms, "InitialUnknown", valueReference=str(vr))
    return _xml(root)


def build_description_fmi3(model: NativeModel) -> bytes:
    """sources/buildDescription.xml of FMI 3.0: one C99 file, the FMI headers are the importer's."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model.name,
                           description="cc -std=c99 -shared -fPIC -ffp-contract=off sources/*.c "
                                       "-I<FMI 3.0 headers> -lm")
    files = ET.SubElement(config, "SourceFileSet", language="C99", compilerOptions="-ffp-contract=off")
    ET.SubElement(files, "SourceFile", name=model.source)
    ET.SubElement(config, "Library", name="m", description="the C math library (libm on Unix)")
    return _xml(root)
