"""Write one case of a scenario as an SSP 1.0 archive (`pvi-cosim export-ssp`).

The archive holds SystemStructure.ssd and the case's FMUs under resources/. The SSD has:
- one component per FMU, with a connector for every input that is driven (by a connection or a
  disturbance), every output, and every parameter the case sets (type, causality, unit);
- system-level input connectors F_d, x_base, v_base, a_base for the disturbance signals the
  scenario routes, connected to the FMU inputs they drive;
- the case's parameter values as one inline system-level ParameterBinding (names `component.variable`,
  the SSP hierarchical names, which is also what `fmpy.ssp.simulate_ssp(parameter_set=...)` expects);
- ssd:Units with the SI base exponents of every unit used;
- DefaultExperiment start/stop, and an Annotation of type `org.pvi-cosim.scenario` holding the step,
  the algorithm, the case and the scenario (YAML) so that `pvi-cosim run system.ssp` can rebuild the
  disturbances, the record and the analysis.
The SSD is validated against the SSP 1.0 schema fmpy bundles before the archive is written.
"""

from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from typing import IO, Any
from xml.etree import ElementTree as ET

import yaml

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import System
from pvi_cosim.core.units import UNITS
from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.io.atomic import atomic_write, check_target
from pvi_cosim.scenario.prepare import prepare
from pvi_cosim.scenario.schema import Scenario

NS = {
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    # OMSimulator reads its annotation by these literal prefixed names (pugixml), so the prefix matters.
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
#: OpenModelica's vendor annotation type (OMSimulator takes the system type and step from it).
OMS_ANNOTATION_TYPE = "org.openmodelica"
#: Our annotation: its type, and the namespace of the element inside it.
ANNOTATION_TYPE = "org.pvi-cosim.scenario"
PVI_NS = "https://github.com/pvi-cosim/ssp/1.0"

#: Scenario signal -> name of the system-level input connector that carries it.
SIGNAL_CONNECTORS = {
    "force": "F_d",
    "base_displacement": "x_base",
    "base_velocity": "v_base",
    "base_acceleration": "a_base",
}
_SSP_TYPES = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Integer"}
_BASE_KEYS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)
ET.register_namespace("pvi", PVI_NS)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _unit_base(unit: str, infos: list[FmuInfo]) -> dict[str, float] | None:
    """SI base exponents of `unit`, from an FMU's own UnitDefinitions, else our table."""
    for info in infos:
        for u in info.model_description.unitDefinitions:
            if u.name == unit and u.baseUnit is not None:
                b = u.baseUnit
                spec = {k: getattr(b, k) for k in _BASE_KEYS if getattr(b, k, 0)}
                if b.factor not in (None, 1, 1.0):
                    spec["factor"] = b.factor
                if b.offset not in (None, 0, 0.0):
                    spec["offset"] = b.offset
                return spec
    return UNITS.get(unit)


def _connector(parent: ET.Element, name: str, kind: str, type_: str, unit: str | None) -> None:
    c = ET.SubElement(parent, _q("ssd", "Connector"), name=name, kind=kind)
    t = ET.SubElement(c, _q("ssc", _SSP_TYPES.get(type_, "Real")))
    if unit and type_ == "Real":
        t.set("unit", unit)


def _scenario_yaml(scenario: Scenario, fmu_names: dict[str, str], csv_names: dict[str, str]) -> str:
    """The scenario as YAML, with FMU and CSV paths pointing into the archive."""
    doc = scenario.model.model_dump(by_alias=True, exclude_none=True, mode="json")
    for name, comp in doc["components"].items():
        if name in fmu_names:
            comp["fmu"] = fmu_names[name]
    for name, spec in doc.get("disturbances", {}).items():
        if name in csv_names:
            spec["path"] = csv_names[name]
    return yaml.safe_dump(doc, sort_keys=False)


def build_ssd(scenario: Scenario, case: str, system: System, fmu_names: dict[str, str],
              csv_names: dict[str, str], source: str | None = None) -> ET.Element:
    """The SystemStructure.ssd root element of `case` (FMU archive names given by `fmu_names`).

    With `source` (the component name of the signal-source FMU in `fmu_names`), the disturbance
    signals come from that component's outputs instead of system input connectors."""
    m = scenario.model
    infos = {c.name: fmu_info(c.fmu) for c in system.components}
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=scenario.name,
                      generationTool="pvi-cosim")
    if m.description:
        root.set("description", m.description)
    sysel = ET.SubElement(root, _q("ssd", "System"), name=scenario.name)
    sysel.set("description", f"case {case}" + (f": {m.cases[case].description}" if m.cases[case].description else ""))
    units: list[str] = []

    def use(unit: str | None) -> str | None:
        if unit and unit not in units:
            units.append(unit)
        return unit

    driven = {(c.target.component, c.target.variable) for c in system.connections}
    for refs in system.inputs.values():
        driven.update((r.component, r.variable) for r in refs)

    if system.inputs and source is None:
        conns = ET.SubElement(sysel, _q("ssd", "Connectors"))
        for signal, refs in system.inputs.items():
            var = infos[refs[0].component].variable(refs[0].variable)
            _connector(conns, SIGNAL_CONNECTORS[signal], "input", "Real", use(var.unit))

    elements = ET.SubElement(sysel, _q("ssd", "Elements"))
    for comp in system.components:
        info = infos[comp.name]
        el = ET.SubElement(elements, _q("ssd", "Component"), name=comp.name,
                           type="application/x-fmu-sharedlibrary", source=fmu_names[comp.name])
        conns = ET.SubElement(el, _q("ssd", "Connectors"))
        for v in info.variables.values():
            if v.causality == "input" and (comp.name, v.name) in driven:
                _connector(conns, v.name, "input", v.type, use(v.unit))
        for v in info.variables.values():
            if v.causality == "output":
                _connector(conns, v.name, "output", v.type, use(v.unit))
        for pname in comp.parameters:
            v = info.variable(pname)
            if v.causality != "input":
                _connector(conns, v.name, "parameter", v.type, use(v.unit))
    if source is not None:
        from pvi_cosim.io import signal_source

        el = ET.SubElement(elements, _q("ssd", "Component"), name=source,
                           type="application/x-fmu-sharedlibrary", source=fmu_names[source])
        conns = ET.SubElement(el, _q("ssd", "Connectors"))
        for signal, unit in signal_source.UNITS.items():
            _connector(conns, signal, "output", "Real", use(unit))

    connections = ET.SubElement(sysel, _q("ssd", "Connections"))
    for signal, refs in system.inputs.items():
        for r in refs:
            # fmpy's reader needs system-side ends without an element attribute (not an empty one).
            start = {"startElement": source} if source is not None else {}
            ET.SubElement(connections, _q("ssd", "Connection"), **start, startConnector=SIGNAL_CONNECTORS[signal],
                          endElement=r.component, endConnector=r.variable)
    for c in system.connections:
        ET.SubElement(connections, _q("ssd", "Connection"), startElement=c.source.component,
                      startConnector=c.source.variable, endElement=c.target.component,
                      endConnector=c.target.variable)
    if not len(connections):
        sysel.remove(connections)

    params = [(comp, name, value) for comp in system.components for name, value in comp.parameters.items()]
    if params and source is None:
        # ParameterBindings belong before the System's Elements (TElement: Connectors, ..., ParameterBindings).
        sysel.insert(list(sysel).index(elements), _bindings(case, params, infos, use, qualified=True))
    elif params:
        # On each component, with bare names: libcosim (0.0.6) applies those and ignores system-level ones.
        for el in elements:
            own = [p for p in params if p[0].name == el.get("name")]
            if own:
                el.append(_bindings(case, own, infos, use, qualified=False))

    if units:
        uel = ET.SubElement(root, _q("ssd", "Units"))
        for name in units:
            base = _unit_base(name, list(infos.values()))
            if base is None:
                raise BadInput(f"{scenario.where}: unit {name!r} has no known SI definition; "
                               "declare it in the FMU's UnitDefinitions")
            u = ET.SubElement(uel, _q("ssc", "Unit"), name=name)
            ET.SubElement(u, _q("ssc", "BaseUnit"), {k: _fmt(v) for k, v in base.items()})
    exp = m.experiment
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(exp.start), stopTime=repr(exp.stop))
    # OMSimulator reads its result settings here and, finding no annotation, warns "Wrong/deprecated
    # content detected"; the file name is its own default for a model without one.
    oms = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"), type=OMS_ANNOTATION_TYPE)
    ET.SubElement(ET.SubElement(oms, _q("oms", "Annotations")), _q("oms", "SimulationInformation"),
                  resultFile=f"{scenario.name}_res.mat", loggingInterval="0.0", bufferSize="10")
    # Both annotations sit on ssd:System: OMSimulator rejects a root-level ssd:Annotations ("wrong xml
    # schema detected") and reads only the *first* ssc:Annotation of the system, so its own comes first.
    annotations = ET.SubElement(sysel, _q("ssd", "Annotations"))
    _oms_annotation(annotations, exp.step)
    ann = ET.SubElement(annotations, _q("ssc", "Annotation"), type=ANNOTATION_TYPE)
    info_el = ET.SubElement(ann, f"{{{PVI_NS}}}Scenario", case=case, stepSize=repr(exp.step),
                            algorithm=exp.algorithm)
    if exp.order:
        info_el.set("order", " ".join(exp.order))
    if source is not None:
        info_el.set("signalSource", source)  # `pvi-cosim run` sets it aside (ssp_import)
    info_el.text = _scenario_yaml(scenario, fmu_names, csv_names)
    return root


def _oms_annotation(parent: ET.Element, step: float) -> None:
    """OpenModelica's annotation as OMSimulator's importer and its test suite spell it: a weakly coupled
    system (co-simulation) with its fixed-step master at the scenario step; the stop time is the
    DefaultExperiment's. Without it OMSimulator's command line cannot add the system at all."""
    ann = ET.SubElement(parent, _q("ssc", "Annotation"), type=OMS_ANNOTATION_TYPE)
    info = ET.SubElement(ET.SubElement(ann, _q("oms", "Annotations")), _q("oms", "SimulationInformation"))
    ET.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma", stepSize=repr(step),
                  absoluteTolerance="1e-06", relativeTolerance="1e-06")


def _bindings(case: str, params: list[tuple[Any, str, Any]], infos: dict[str, FmuInfo],
              use: Any, qualified: bool) -> ET.Element:
    """An inline ssd:ParameterBindings of `params` (component, name, value); names `component.name`
    when `qualified` (a system-level binding), else bare (a component's own)."""
    bindings = ET.Element(_q("ssd", "ParameterBindings"))
    binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
    values = ET.SubElement(binding, _q("ssd", "ParameterValues"))
    pset = ET.SubElement(values, _q("ssv", "ParameterSet"), version="1.0", name=case)
    plist = ET.SubElement(pset, _q("ssv", "Parameters"))
    for comp, name, value in params:
        v = infos[comp.name].variable(name)
        p = ET.SubElement(plist, _q("ssv", "Parameter"), name=f"{comp.name}.{name}" if qualified else name)
        tv = ET.SubElement(p, _q("ssv", _SSP_TYPES.get(v.type, "Real")), value=_fmt(_typed(v.type, value)))
        if v.type == "Real" and v.unit:
            tv.set("unit", use(v.unit))
    return bindings


def _typed(type_: str, value: Any) -> Any:
    if type_ == "Real":
        return float(value)
    if type_ in ("Integer", "Enumeration"):
        return int(value)
    if type_ == "Boolean":
        if isinstance(value, str):
            return value.strip().lower() in ("true", "1")
        return bool(value)
    return value


def validate_ssd(xml: bytes, where: str, member: str = "SystemStructure.ssd",
                 schema_file: str = "SystemStructureDescription.xsd") -> None:
    """Validate an SSD (or, with `schema_file`, another SSP file) against the SSP 1.0 schema bundled with fmpy."""
    from fmpy.ssp import ssd as fmpy_ssd
    from lxml import etree

    schema = etree.XMLSchema(file=str(Path(fmpy_ssd.__file__).parent / "schema" / schema_file))
    try:
        doc = etree.fromstring(xml)
    except etree.XMLSyntaxError as exc:
        raise BadInput(f"{where}: {member}: not well-formed XML ({exc})") from None
    if not schema.validate(doc):
        err = schema.error_log[0]
        raise BadInput(f"{where}: {member} line {err.line}: {err.message}")


def check_exportable(scenario: Scenario, system: System, what: str) -> None:
    """Refuse what an SSP archive or a container FMU cannot carry: converted or scaled connections,
    table signals, FMI 3.0 components (the formats and fmpy's runtimes take FMI 2.0 Reals here)."""
    for i, c in enumerate(system.connections):
        if c.convert is not None or c.scale is not None:
            raise BadInput(f"{scenario.where}: connections.{i}: {what} cannot carry convert: or scale:; "
                           "run the scenario with pvi-cosim run instead")
    for signal in system.inputs:
        if signal not in SIGNAL_CONNECTORS:
            raise BadInput(f"{scenario.where}: inputs.{signal}: {what} carries the four PVI signals only, "
                           "not table columns")
    base = scenario.model.experiment.step
    for comp in system.components:
        info = fmu_info(comp.fmu)
        if info.version != "2.0":
            raise BadInput(f"{scenario.where}: components.{comp.name}: {what} takes FMI 2.0 FMUs here")
        # what these formats cannot say would otherwise be dropped without a word: every FMU would
        # step at the base step, as co-simulation, in the importer's process
        if comp.step is not None and comp.step != base:
            raise BadInput(f"{scenario.where}: components.{comp.name}.step: {what} runs every FMU at "
                           f"experiment.step ({base:g} s); a component's own rate is not exported yet: run it "
                           "with pvi-cosim run, or remove the key")
        if info.interface(comp.interface) != "co-simulation":
            raise BadInput(f"{scenario.where}: components.{comp.name}.interface: {what} takes co-simulation FMUs; "
                           f"{Path(comp.fmu).name} would run as model exchange: run it with pvi-cosim run")


def export_ssp(scenario: Scenario, case: str, out: Path, *, self_contained: bool = False) -> Path:
    """Write `case` of `scenario` as an SSP archive at `out`; returns `out`.

    `self_contained`: the case's disturbance signals go into the archive as a signal-source FMU
    (`pvi_cosim.io.signal_source`) connected to the FMU inputs they drive, so the system has no
    input connectors and any SSP tool runs the whole experiment."""
    out = Path(out)
    check_target(out)  # before any work: a folder or a device there is refused at once
    if case not in scenario.model.cases:
        raise BadInput(f"{scenario.where}: no case {case!r} (cases: {', '.join(scenario.cases)})")
    system = prepare(scenario, [case])[case]
    check_exportable(scenario, system, "export-ssp")
    with tempfile.TemporaryDirectory(prefix="pvi-ssp-export-") as tmp:
        source = _signal_source(scenario, system, Path(tmp)) if self_contained and system.inputs else None
        return _write_ssp(scenario, case, system, out, source)


def _signal_source(scenario: Scenario, system: System, tmp: Path) -> tuple[str, Path]:
    """(component name, FMU file) of the case's signal source, written into `tmp`."""
    from pvi_cosim.io.signal_source import write_signal_source
    from pvi_cosim.scenario.prepare import signal_grid
    from pvi_cosim.signals import disturbances

    names = {c.name for c in system.components}
    name = next(n for n in ("signals", "signal_source", "pvi_signals") if n not in names)
    sources = disturbances.build_sources(scenario.model.disturbances, scenario.where, scenario.path.parent)
    grid = signal_grid(scenario)
    signals = disturbances.evaluate(sources, grid, scenario.where)
    return name, write_signal_source(tmp / "signals.fmu", grid, {k: signals[k] for k in system.inputs})


def _write_ssp(scenario: Scenario, case: str, system: System, out: Path, source: tuple[str, Path] | None) -> Path:
    fmu_names: dict[str, str] = {}
    files: dict[str, Path] = {}
    for comp in system.components:
        arc = f"resources/{comp.fmu.name}"
        if arc in files and files[arc].resolve() != comp.fmu.resolve():
            arc = f"resources/{comp.name}_{comp.fmu.name}"
        files[arc] = comp.fmu
        fmu_names[comp.name] = arc
    csv_names: dict[str, str] = {}
    for name, spec in scenario.model.disturbances.items():
        if spec.get("kind") in ("csv", "record") and "path" in spec:
            p = Path(str(spec["path"]))
            p = p if p.is_absolute() else scenario.path.parent / p
            arc = f"resources/{name}_{p.name}"
            files[arc] = p
            csv_names[name] = arc
    if source is not None:
        fmu_names[source[0]] = arc = f"resources/{source[0]}.fmu"
        files[arc] = source[1]
    root = build_ssd(scenario, case, system, fmu_names, csv_names, source[0] if source else None)
    ET.indent(root)
    xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    validate_ssd(xml, str(out))

    def pack(fh: IO[bytes]) -> None:
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", xml)
            for arc, path in files.items():
                zf.write(path, arc)

    return atomic_write(out, pack, binary=True)


def fmpy_parameter_set(ssp: Path) -> Any:
    """The archive's parameter values (system- and component-level) as an fmpy ParameterSet for
    `fmpy.ssp.simulate_ssp(..., parameter_set=...)`, which does not apply the SSD's bindings itself.

    Values are converted to Python types: fmpy sets a Boolean as `value != 0.0`, which is True for
    the string "false".
    """
    from fmpy.ssp.ssd import ParameterSet, read_ssd

    ssd = read_ssd(str(ssp))
    out = ParameterSet(name="pvi-cosim")
    owners = [("", ssd.system)] + [(f"{c.name}.", c) for c in ssd.system.elements]
    for owner, element in owners:  # system-level bindings (plain export), component-level (self-contained)
        for binding in element.parameterBindings:
            prefix = owner + (binding.prefix or "")
            for pset in binding.parameterValues:
                for p in pset.parameters:
                    p.name = prefix + p.name
                    p.value = _typed(p.type, p.value) if p.type in ("Real", "Integer", "Boolean") else p.value
                    out.parameters.append(p)
    return out


def fmpy_ssp_inputs(signals: dict[str, Any], start: float, step: float) -> dict[str, Any]:
    """`input=` functions for `fmpy.ssp.simulate_ssp` that feed a component step k with signal[k],
    as our master does.

    simulate_ssp sets the system connectors at t_k but copies them to the components only after
    the step of t_k, so a component steps on the value given one step earlier: f(t_k) must return
    signal[k+1]. Step 0 sees the connectors' initial 0.0 (the equality needs signal[0] == 0, true
    for the shipped disturbances, which start at rest).
    """
    def hold(values: Any) -> Any:
        n = len(values)
        return lambda t: float(values[min(round((t - start) / step) + 1, n - 1)])

    return {SIGNAL_CONNECTORS[name]: hold(values) for name, values in signals.items() if name in SIGNAL_CONNECTORS}
