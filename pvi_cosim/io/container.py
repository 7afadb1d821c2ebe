"""Pack one case's closed loop into a single FMI 2.0 co-simulation FMU (`pvi-cosim export-fmu`).

The FMU carries the case's FMUs unpacked under resources/<component>/, a description of the coupling
(resources/container.txt) and our own C runtime (pvi_cosim/toolchain/container/pvicontainer.c, no
Python in it) as its binary: it couples the inner FMUs with the scenario's algorithm (`sampled` in its
order, or `jacobi`) at the scenario step, passes the inputs at the start time and the initial outputs
as our master does, and so equals `pvi-cosim run` to the bit. Interface of the container:
- inputs F_d, x_base, v_base, a_base: the disturbance signals the scenario routes, each mapped to
  every FMU input the signal drives, held over each communication step;
- outputs: the payload signals (a_p, v_p, x_p, acc_sensor of the plant, V_valve of the controller)
  and the scenario's other recorded outputs; named by the variable name, or component.variable when
  two components share it;
- parameters: every Real, Integer and Boolean parameter of every component as `component.variable`;
  start values are the case's values (set at initialization, as our master sets them) or the FMU's
  own values (set only when the host sets them).
`native=True` refuses inner FMUs that need Python (pythonfmu's), for a closed loop without Python.
See docs/ssp.md.
"""

from __future__ import annotations

import copy
import tempfile
import uuid
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.fmi.fmu import FmuInfo, FmuInstance
from pvi_cosim.io.atomic import check_target, copy_file
from pvi_cosim.io.ssp_export import SIGNAL_CONNECTORS, _fmt, _typed, check_exportable
from pvi_cosim.scenario.prepare import prepare
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain import container as runtime

#: The payload signals every closed-loop FMU offers when its FMUs have them.
PAYLOAD_OUTPUTS = ("plant.a_p", "plant.v_p", "plant.x_p", "plant.acc_sensor", "controller.V_valve")
MODEL_IDENTIFIER = "PviClosedLoop"
_TYPE_CODE = {"Real": "R", "Integer": "I", "Boolean": "B"}


@dataclass
class _Var:
    """A variable of the container and where it goes inside."""

    name: str
    type: str
    causality: str
    variability: str
    start: Any
    unit: str | None
    description: str
    targets: list[tuple[int, int]] = field(default_factory=list)  # (component, vr or out slot)
    apply: bool = False  # a parameter the case sets: the runtime sets it at initialization


@dataclass
class _Plan:
    """Everything the container FMU is made of, before it is written."""

    components: list[tuple[str, Path, FmuInfo]]
    variables: list[_Var]
    ins: list[list[tuple[int, str, int, int]]]  # per component: (vr, 'c'|'x', a, b)
    outs: list[list[int]]  # per component: output vrs read after every step
    order: list[int]
    algorithm: str
    platforms: list[str]


def _instantiated_reals(fmu: Path, name: str, names: list[str]) -> dict[str, float]:
    """The Real parameters' values in a freshly instantiated FMU.

    A parameter's start value must be the FMU's own value to the last bit; pythonfmu writes start
    values rounded to 16 digits (10/9.80665 becomes 1.019716212977928).
    """
    if not names:
        return {}
    with FmuInstance(fmu_info(fmu), name, logging_on=False) as inst:
        return dict(zip(names, inst.get_reals(names), strict=True))


def output_names(refs: list[VarRef]) -> dict[VarRef, str]:
    """Container output name of each component output: the bare variable name unless it repeats."""
    bare = [r.variable for r in refs]
    return {r: r.variable if bare.count(r.variable) == 1 else str(r) for r in refs}


def _model_identifier(info: FmuInfo) -> str:
    return info.model_description.coSimulation.modelIdentifier


def _binaries(fmu: Path, model_identifier: str) -> set[str]:
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
    return {p for p, suffix in runtime.SUFFIX.items() if f"binaries/{p}/{model_identifier}{suffix}" in names}


def _needs_python(fmu: Path) -> bool:
    with zipfile.ZipFile(fmu) as z:
        return "resources/slavemodule.txt" in z.namelist()  # pythonfmu's slave module marker


def _platforms(scenario: Scenario, system: System, infos: dict[str, FmuInfo]) -> list[str]:
    """The platforms every inner FMU has a binary for and this machine can build the runtime for."""
    common = set(runtime.platforms())
    for c in system.components:
        common &= _binaries(c.fmu, _model_identifier(infos[c.name]))
    if not common:
        raise BadInput(f"{scenario.where}: export-fmu: no platform (linux64, win64) has a binary in every FMU "
                       "and a compiler here for the runtime")
    return sorted(common)


def plan_container(scenario: Scenario, case: str, *, native: bool = False) -> _Plan:
    """The container of `case`: its components, variables, coupling and platforms."""
    system = prepare(scenario, [case])[case]
    check_exportable(scenario, system, "export-fmu")
    infos = {c.name: fmu_info(c.fmu) for c in system.components}
    if native:
        for c in system.components:
            if _needs_python(c.fmu):
                raise BadInput(f"{scenario.where}: components.{c.name}: export-fmu --native: {Path(c.fmu).name} is a "
                               "Python (pythonfmu) FMU; use a native FMU (docs/native.md) or export without --native")
    index = {c.name: i for i, c in enumerate(system.components)}
    ins: list[list[tuple[int, str, int, int]]] = [[] for _ in system.components]
    outs: list[list[int]] = [[] for _ in system.components]

    def vr(ref: VarRef) -> int:
        return infos[ref.component].variable(ref.variable).vr

    def out_slot(ref: VarRef) -> int:
        slots = outs[index[ref.component]]
        if vr(ref) not in slots:
            slots.append(vr(ref))
        return slots.index(vr(ref))

    variables: list[_Var] = []
    for signal, refs in system.inputs.items():
        unit = infos[refs[0].component].variable(refs[0].variable).unit
        variables.append(_Var(SIGNAL_CONNECTORS[signal], "Real", "input", "continuous", 0.0, unit,
                              f"disturbance: {signal}"))
        for ref in refs:
            ins[index[ref.component]].append((vr(ref), "x", len(variables) - 1, 0))
    for c in system.connections:
        src = out_slot(c.source)
        ins[index[c.target.component]].append((vr(c.target), "c", index[c.source.component], src))

    wanted = [VarRef.parse(r) for r in PAYLOAD_OUTPUTS]
    wanted += [VarRef.parse(r) for r in scenario.model.record.variables if VarRef.parse(r) not in wanted]
    exposed = [r for r in wanted if r.component in infos and r.variable in infos[r.component].variables
               and infos[r.component].variable(r.variable).causality == "output"
               and infos[r.component].variable(r.variable).type == "Real"]
    for ref, name in output_names(exposed).items():
        v = infos[ref.component].variable(ref.variable)
        variables.append(_Var(name, "Real", "output", "continuous", None, v.unit,
                              f"{ref}: {v.description or ''}".strip(), [(index[ref.component], out_slot(ref))]))

    for comp in system.components:
        params = [v for v in infos[comp.name].variables.values()
                  if v.causality == "parameter" and v.type in _TYPE_CODE]
        actual = _instantiated_reals(comp.fmu, comp.name, [v.name for v in params if v.type == "Real"])
        for v in params:
            start = comp.parameters.get(v.name, actual.get(v.name, v.start))
            variables.append(_Var(f"{comp.name}.{v.name}", v.type, "parameter", v.variability or "fixed",
                                  _typed(v.type, start), v.unit, v.description or "",
                                  [(index[comp.name], v.vr)], apply=v.name in comp.parameters))
    order = [index[n] for n in (system.order or [c.name for c in system.components])]
    comps = [(c.name, Path(c.fmu), infos[c.name]) for c in system.components]
    return _Plan(comps, variables, ins, outs, order, scenario.model.experiment.algorithm,
                 _platforms(scenario, system, infos))


def _hex(value: Any, type_: str) -> str:
    if type_ == "Real":
        return float(value).hex()
    return str(int(bool(value)) if type_ == "Boolean" else int(value))


def config_text(plan: _Plan, guid: str, step: float) -> str:
    """resources/container.txt: the coupling as the runtime reads it (format in pvicontainer.c)."""
    lines = ["pvi-container 1", f"guid {guid}", f"algorithm {plan.algorithm}", f"step {float(step).hex()}"]
    lines += [f"component {name} {_model_identifier(info)} {info.model_description.guid}"
              for name, _, info in plan.components]
    lines.append("order " + " ".join(map(str, plan.order)))
    for k, slots in enumerate(plan.ins):
        lines += [f"in {k} {vr} {kind} {a}" + (f" {b}" if kind == "c" else "") for vr, kind, a, b in slots]
    for k, slots in enumerate(plan.outs):
        lines += [f"out {k} {vr}" for vr in slots]
    for vr, v in enumerate(plan.variables):
        start = 0.0 if v.start is None else v.start
        targets = " ".join(f"{c} {r}" for c, r in v.targets)
        lines.append(f"var {vr} {_TYPE_CODE[v.type]} {v.causality[0]} {int(v.apply)} {_hex(start, v.type)} {targets}"
                     .rstrip())
    return "\n".join(lines) + "\n"


def model_description(plan: _Plan, scenario: Scenario, case: str, guid: str) -> bytes:
    """The container's modelDescription.xml (FMI 2.0 co-simulation)."""
    exp = scenario.model.experiment
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": f"{scenario.name}_{case}", "guid": guid,
        "description": f"pvi-cosim closed loop: scenario {scenario.name}, case {case} ({plan.algorithm} coupling "
                       f"at {exp.step!r} s inside)",
        "generationTool": "pvi-cosim export-fmu (pvicontainer)", "variableNamingConvention": "flat",
        "numberOfEventIndicators": "0"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": MODEL_IDENTIFIER, "canHandleVariableCommunicationStepSize": "true",
        "canNotUseMemoryManagementFunctions": "true"})
    units = {v.unit for v in plan.variables if v.unit}
    defs, seen = ET.SubElement(root, "UnitDefinitions"), set()
    for _, fmu, _ in plan.components:
        with zipfile.ZipFile(fmu) as z:
            inner = ET.fromstring(z.read("modelDescription.xml"))
        for u in inner.findall("UnitDefinitions/Unit"):
            if u.get("name") in units and u.get("name") not in seen:
                defs.append(copy.deepcopy(u))
                seen.add(u.get("name"))
    if not len(defs):
        root.remove(defs)
    cats = ET.SubElement(root, "LogCategories")
    for name in ("logStatusError", "logAll"):
        ET.SubElement(cats, "Category", name=name)
    ET.SubElement(root, "DefaultExperiment", startTime=repr(exp.start), stopTime=repr(exp.stop),
                  stepSize=repr(exp.step))
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(plan.variables):
        attrs = {"name": v.name, "valueReference": str(vr), "causality": v.causality, "variability":
                 v.variability if v.type == "Real" or v.causality == "parameter" else "discrete"}
        if v.description:
            attrs["description"] = v.description
        attrs["initial"] = {"output": "calculated", "parameter": "exact"}.get(v.causality, "")
        if not attrs["initial"]:
            del attrs["initial"]
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs = {} if v.start is None else {"start": _fmt(v.start)}
        if v.unit and v.type == "Real":
            tattrs["unit"] = v.unit
        ET.SubElement(sv, v.type, tattrs)
    ms = ET.SubElement(root, "ModelStructure")
    outputs = [i for i, v in enumerate(plan.variables, start=1) if v.causality == "output"]
    out_el, init_el = ET.SubElement(ms, "Outputs"), ET.SubElement(ms, "InitialUnknowns")
    for i in outputs:
        # The container's inputs reach the inner FMUs only in doStep: no output depends on them directly.
        ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
        ET.SubElement(init_el, "Unknown", index=str(i))
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def export_container_fmu(scenario: Scenario, case: str, out: Path, *, native: bool = False) -> Path:
    """Write `case` of `scenario` as one closed-loop FMI 2.0 co-simulation FMU at `out`; returns `out`."""
    out = Path(out)
    check_target(out)  # before any work: a folder or a device there is refused at once
    if case not in scenario.model.cases:
        raise BadInput(f"{scenario.where}: no case {case!r} (cases: {', '.join(scenario.cases)})")
    plan = plan_container(scenario, case, native=native)
    guid = "{" + str(uuid.uuid4()) + "}"
    binaries = {p: runtime.runtime(p) for p in plan.platforms}
    with tempfile.TemporaryDirectory(prefix="pvi-container-") as tmp:
        staged = Path(tmp) / "closed_loop.fmu"
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", model_description(plan, scenario, case, guid))
            z.writestr("resources/container.txt", config_text(plan, guid, scenario.model.experiment.step))
            for platform, binary in binaries.items():
                z.write(binary, f"binaries/{platform}/{MODEL_IDENTIFIER}{runtime.SUFFIX[platform]}")
            for name, fmu, _ in plan.components:
                with zipfile.ZipFile(fmu) as inner:
                    for item in inner.infolist():
                        if not item.is_dir():
                            item_out = copy.copy(item)
                            item_out.filename = f"resources/{name}/{item.filename}"
                            z.writestr(item_out, inner.read(item), compress_type=zipfile.ZIP_DEFLATED)
        return copy_file(staged, out)


def zoh_input(t: np.ndarray, signals: dict[str, np.ndarray]) -> np.ndarray:
    """fmpy `input=` array that drives the container as our master drives the FMUs: signals[name][0]
    at the start time (initialization included) and signals[name][k] held over [t_k, t_k+1).

    Every grid time after the first appears twice (value before, value after): fmpy treats that as a
    discontinuity and applies the value after it at the communication point.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        raise ValueError("zoh_input needs at least two grid points")
    times = np.repeat(t, 2)[1:]
    dtype = [("time", np.float64)] + [(SIGNAL_CONNECTORS[s], np.float64) for s in signals]
    arr = np.zeros(len(times), dtype=dtype)
    arr["time"] = times
    for s, v in signals.items():
        arr[SIGNAL_CONNECTORS[s]] = np.repeat(np.asarray(v, dtype=float), 2)[:-1]
    return arr
