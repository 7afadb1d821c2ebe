"""Read an SSP 1.0 archive into a `Scenario`, so `pvi-cosim run system.ssp` runs it like a YAML file.

What is read: one System with FMU components packed in the archive (`resources/...`), connections
between component connectors and from the system's input connectors F_d, x_base, v_base, a_base
(the disturbance inputs; the signal names force, base_displacement, base_velocity, base_acceleration
are accepted too), parameter bindings with inline values or an .ssv file in the archive (on the
system with hierarchical names `component.variable`, or on a component with bare names; a binding's
prefix is honoured), DefaultExperiment start/stop, and our own annotation (type
`org.pvi-cosim.scenario`: step, algorithm, case, and the scenario YAML whose disturbances, record,
limits and analysis are used). Everything else that changes what runs is refused with a BadInput
naming the file and the element: nested systems, signal dictionaries, non-FMU components, sources
outside the archive, parameter mappings, connection transformations, other system inputs.

A scenario YAML given with `scenario_file` supplies the disturbances, experiment, record, limits and
analysis instead of the annotation (for archives written by other tools); the system itself always
comes from the SSD.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from pydantic import ValidationError

from pvi_cosim.core import archive
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import name_problem, number_problem, parse_number
from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.io.ssp_export import ANNOTATION_TYPE, NS, PVI_NS, SIGNAL_CONNECTORS, _typed, validate_ssd
from pvi_cosim.scenario.schema import (
    Scenario,
    ScenarioModel,
    apply_overrides,
    check_numbers,
    format_validation,
    load_scenario_doc,
    parse_yaml_text,
)
from pvi_cosim.signals import kinds

#: System input connector name -> scenario signal.
CONNECTOR_SIGNALS = {**{v: k for k, v in SIGNAL_CONNECTORS.items()}, **{k: k for k in SIGNAL_CONNECTORS}}
FMU_TYPE = "application/x-fmu-sharedlibrary"
#: Sections a scenario file (or our annotation) contributes to an SSP run.
RUN_SECTIONS = ("name", "description", "disturbances", "experiment", "record", "limits", "analysis")


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


class _Ssd:
    """The parsed SystemStructure.ssd of one archive, checked for what we support."""

    def __init__(self, path: Path, xml: bytes, names: set[str]) -> None:
        self.path = path
        self.where = f"{path}: SystemStructure.ssd"
        self.names = names
        try:
            root = ET.fromstring(xml)
        except ET.ParseError as exc:
            raise BadInput(f"{self.where}: not well-formed XML ({exc})") from None
        if root.tag != _q("ssd", "SystemStructureDescription"):
            raise BadInput(f"{self.where}: root element is {root.tag}, not an SSP 1.0 SystemStructureDescription")
        validate_ssd(xml, str(path))
        self.root = root
        self.system = root.find(_q("ssd", "System"))
        self.sys_name = self.system.get("name")
        self.at = f"{self.where}: System {self.sys_name!r}"
        self.components: dict[str, dict[str, Any]] = {}
        self.connections: list[tuple[str, str, str, str]] = []
        self.inputs: dict[str, list[str]] = {}
        self.bindings: list[tuple[str, ET.Element]] = []  # (owner component or "", ParameterBinding)
        self._refuse_unsupported()
        self._read()

    def _refuse_unsupported(self) -> None:
        s = self.system
        elements = s.find(_q("ssd", "Elements"))
        for el in list(elements) if elements is not None else []:
            kind = el.tag.rpartition("}")[2]
            if kind == "System":
                raise BadInput(f"{self.at}: Elements/System {el.get('name')!r}: nested systems are not supported; "
                               "flatten the system into one level of FMU components")
            if kind == "SignalDictionaryReference":
                raise BadInput(f"{self.at}: Elements/SignalDictionaryReference {el.get('name')!r}: signal "
                               "dictionaries are not supported; connect the connectors directly")
        if s.find(_q("ssd", "SignalDictionaries")) is not None:
            raise BadInput(f"{self.at}: SignalDictionaries: signal dictionaries are not supported")

    def _read(self) -> None:
        s = self.system
        for c in s.findall(f"{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}"):
            name, kind = c.get("name"), c.get("kind")
            key = f"{self.at}: Connector {name!r}"
            if kind == "input":
                if name not in CONNECTOR_SIGNALS:
                    raise BadInput(f"{key}: a system input must be one of the disturbance inputs "
                                   f"{', '.join(SIGNAL_CONNECTORS.values())}; pvi-cosim has no source for others")
                self.inputs[name] = []
            elif kind != "output":
                raise BadInput(f"{key}: system connectors of kind {kind!r} are not supported (only input, output)")
        for b in s.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
            self.bindings.append(("", b))
        for el in s.findall(f"{_q('ssd', 'Elements')}/{_q('ssd', 'Component')}"):
            self._component(el)
        for i, c in enumerate(s.findall(f"{_q('ssd', 'Connections')}/{_q('ssd', 'Connection')}")):
            self._connection(i, c)

    def _component(self, el: ET.Element) -> None:
        name = el.get("name")
        key = f"{self.at}: Component {name!r}"
        ctype = el.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            raise BadInput(f"{key}: type {ctype!r} is not supported; only FMU components ({FMU_TYPE})")
        if el.get("implementation", "any") == "ModelExchange":
            raise BadInput(f"{key}: implementation ModelExchange is not supported; pvi-cosim runs co-simulation FMUs")
        source = el.get("source", "")
        if ":" in source.split("/")[0] or source.startswith("/") or ".." in source.split("/") or "#" in source:
            raise BadInput(f"{key}: source {source!r} is not a relative path inside the archive; "
                           "remote or absolute sources are not supported, pack the FMU under resources/")
        if source not in self.names:
            raise BadInput(f"{key}: source {source!r} is not in the archive")
        if name in self.components:
            raise BadInput(f"{key}: a second component with this name")
        if "." in name:
            raise BadInput(f"{key}: component names with a '.' are not supported (pvi-cosim names variables "
                           "component.variable)")
        if name_problem(name):
            raise BadInput(f"{key}: {name_problem(name)}")
        connectors = {c.get("name"): c.get("kind")
                      for c in el.findall(f"{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}")}
        self.components[name] = {"source": source, "connectors": connectors}
        for b in el.findall(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}"):
            self.bindings.append((name, b))

    def _end(self, c: ET.Element, side: str, key: str) -> tuple[str | None, str]:
        element, connector = c.get(f"{side}Element"), c.get(f"{side}Connector")
        if element is None:
            return None, connector
        if element not in self.components:
            raise BadInput(f"{key}: {side}Element {element!r} is not a component of the system")
        if connector not in self.components[element]["connectors"]:
            raise BadInput(f"{key}: {side}Connector {connector!r} is not a connector of component {element!r}")
        return element, connector

    def _connection(self, i: int, c: ET.Element) -> None:
        key = (f"{self.at}: Connection {i} ({c.get('startElement') or ''}.{c.get('startConnector')} -> "
               f"{c.get('endElement') or ''}.{c.get('endConnector')})").replace(" (.", " (")
        if len(c):
            extra = [x.tag.rpartition("}")[2] for x in c if x.tag.rpartition("}")[2] not in
                     ("ConnectionGeometry", "Annotations")]
            if extra:
                raise BadInput(f"{key}: {extra[0]} is not supported; connections must copy values unchanged")
        se, sc = self._end(c, "start", key)
        ee, ec = self._end(c, "end", key)
        if se is None and ee is None:
            raise BadInput(f"{key}: connects two system connectors; not supported")
        if se is None or ee is None:
            sys_conn, (el, conn) = (sc, (ee, ec)) if se is None else (ec, (se, sc))
            if sys_conn in self.inputs:
                self.inputs[sys_conn].append(f"{el}.{conn}")
            # A component output exposed on a system output connector: recorded under its own name.
            return
        self.connections.append((se, sc, ee, ec))

    # -- parameters ---------------------------------------------------------------------------

    def parameters(self) -> dict[str, dict[str, Any]]:
        """component -> {variable: value}; component bindings override system ones (SSP 1.0 rule)."""
        out: dict[str, dict[str, Any]] = {name: {} for name in self.components}
        order = [b for b in self.bindings if b[0] == ""] + [b for b in self.bindings if b[0] != ""]
        for owner, b in order:
            key = f"{self.at}: " + (f"Component {owner!r}: " if owner else "") + "ParameterBinding"
            btype = b.get("type", "application/x-ssp-parameter-set")
            if btype != "application/x-ssp-parameter-set":
                raise BadInput(f"{key}: type {btype!r} is not supported (only SSP parameter sets)")
            if b.find(_q("ssd", "ParameterMapping")) is not None:
                raise BadInput(f"{key}: ParameterMapping is not supported; use the variables' own names")
            if b.get("sourceBase", "SSD") != "SSD":
                raise BadInput(f"{key}: sourceBase {b.get('sourceBase')!r} is not supported")
            source = b.get("source")
            if source is not None:
                if source not in self.names:
                    raise BadInput(f"{key}: source {source!r} is not a parameter file in the archive")
                with archive.open_archive(self.path, "SSP") as zf:
                    data = archive.read_member(zf, source, str(self.path))
                validate_ssd(data, str(self.path), source, "SystemStructureParameterValues.xsd")
                sets = [ET.fromstring(data)]
                key = f"{key} {source}"
            else:
                sets = b.findall(f"{_q('ssd', 'ParameterValues')}/{_q('ssv', 'ParameterSet')}")
            prefix = b.get("prefix", "")
            for pset in sets:
                seen: set[str] = set()
                for p in pset.findall(f"{_q('ssv', 'Parameters')}/{_q('ssv', 'Parameter')}"):
                    name = prefix + p.get("name", "")
                    if name in seen:  # which value wins differs between tools: refuse, do not pick one
                        raise BadInput(f"{key}: Parameter {name!r} appears twice in one parameter set; "
                                       "give each parameter once")
                    seen.add(name)
                    comp, var = (owner, name) if owner else self._split(name, key)
                    out[comp][var] = self._value(p, f"{key}: Parameter {name!r}")
        return out

    def _split(self, name: str, key: str) -> tuple[str, str]:
        comp, _, var = name.partition(".")
        if comp in self.components and var:
            return comp, var
        raise BadInput(f"{key}: Parameter {name!r}: not of the form component.variable with a component of "
                       f"the system ({', '.join(self.components)})")

    @staticmethod
    def _value(p: ET.Element, key: str) -> Any:
        for child in p:
            kind = child.tag.rpartition("}")[2]
            if kind in ("Real", "Integer", "Boolean", "String"):
                text = child.get("value")
                if kind == "Real":
                    return _number(text, f"{key}: Real value")
                try:
                    if kind == "Boolean" and text.strip().lower() not in ("true", "false", "1", "0"):
                        raise ValueError(text)
                    value = _typed(kind, text)
                except (TypeError, ValueError, AttributeError):
                    raise BadInput(f"{key}: {text!r:.40} is not a valid {kind}") from None
                problem = number_problem(value)
                if problem:
                    raise BadInput(f"{key}: {problem}")
                return value
            if kind in ("Enumeration", "Binary"):
                raise BadInput(f"{key}: {kind} parameter values are not supported")
        raise BadInput(f"{key}: no value")

    # -- run settings -------------------------------------------------------------------------

    def annotation(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """(our annotation's attributes, its scenario YAML as a mapping), both empty when absent."""
        # On ssd:System since OMSimulator could import our archives; at the root in older archives.
        path = f"{_q('ssd', 'Annotations')}/{_q('ssc', 'Annotation')}"
        for a in [*self.system.findall(path), *self.root.findall(path)]:
            if a.get("type") != ANNOTATION_TYPE:
                continue
            el = a.find(f"{{{PVI_NS}}}Scenario")
            if el is None:
                raise BadInput(f"{self.where}: Annotation {ANNOTATION_TYPE}: no pvi:Scenario element")
            doc = parse_yaml_text(el.text or "", f"{self.where}: Annotation {ANNOTATION_TYPE}") or {}
            if not isinstance(doc, dict):
                raise BadInput(f"{self.where}: Annotation {ANNOTATION_TYPE}: the scenario is not a mapping")
            return dict(el.attrib), doc
        return {}, {}

    def default_experiment(self) -> dict[str, float]:
        de = self.root.find(_q("ssd", "DefaultExperiment"))
        out: dict[str, float] = {}
        if de is not None:
            for attr, key in (("startTime", "start"), ("stopTime", "stop")):
                if de.get(attr) is not None:
                    out[key] = _number(de.get(attr), f"{self.where}: DefaultExperiment {attr}")
        return out


def _number(text: str | None, key: str) -> float:
    """`text` under the number rule (pvi_cosim.core.limits), or BadInput naming `key` (not quoting text)."""
    try:
        return parse_number(text)
    except ValueError as exc:
        raise BadInput(f"{key}: {exc}") from None


@contextlib.contextmanager
def load_ssp(path: Path | str, overrides: list[str] | None = None,
             scenario_file: Path | str | None = None) -> Iterator[Scenario]:
    """Unpack an SSP archive and yield it as a one-case `Scenario` (removed again on exit).

    `overrides` are `--set key=value` items applied to the scenario built from the archive;
    `scenario_file` supplies disturbances, experiment, record, limits and analysis (see module doc).
    """
    path = Path(path)
    if not path.is_file():
        raise BadInput(f"{path}: SSP file not found")
    tmp = Path(tempfile.mkdtemp(prefix="pvi-ssp-"))
    try:
        with archive.open_archive(path, "SSP") as zf:
            names = set(zf.namelist())
            if "SystemStructure.ssd" not in names:
                raise BadInput(f"{path}: no SystemStructure.ssd in the archive")
            ssd = _Ssd(path, archive.read_member(zf, "SystemStructure.ssd", str(path)), names)
        archive.extract(path, tmp, "SSP")
        yield _scenario(ssd, tmp, overrides or [], Path(scenario_file) if scenario_file else None)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _file_keys(spec: object) -> list[str]:
    """The keys of a disturbance spec that name files (the kind registry's `path_keys`; for a kind
    that is not registered, which is refused later, every key any kind uses for a file)."""
    if not isinstance(spec, dict):
        return []
    kind = kinds.get(spec.get("kind")) if isinstance(spec.get("kind"), str) else None
    keys = kind.path_keys if kind is not None else {k for n in kinds.names() for k in kinds.get(n).path_keys}
    return [k for k in keys if k in spec]


def _inside(root: Path, value: object, key: str) -> Path:
    """The file `value` names relative to the unpacked archive `root`; BadInput, without opening
    anything, for an absolute path or one that leaves the archive (also through `..` or a link)."""
    text = str(value)
    p = Path(text)
    if p.is_absolute() or "\\" in text or "\0" in text:
        raise BadInput(f"{key}: {text!r:.80} is not a path inside the archive; an SSP may only name its own files")
    resolved = (root / p).resolve()
    if not resolved.is_relative_to(root.resolve()):
        raise BadInput(f"{key}: {text!r:.80} leaves the archive; an SSP may only name its own files")
    return resolved


_KIND_CAUSALITY = {"input": "input", "output": "output", "parameter": "parameter",
                   "calculatedParameter": "calculatedParameter"}


def _check_components(ssd: _Ssd, root: Path) -> None:
    """Each component is an FMI 2.0 co-simulation FMU that has its connectors, with matching causality."""
    for name, comp in ssd.components.items():
        key = f"{ssd.at}: Component {name!r} ({comp['source']})"
        fmu = root / comp["source"]
        try:
            info = fmu_info(fmu)
        except BadInput as exc:
            raise BadInput(f"{key}: {str(exc).replace(str(fmu) + ': ', '')}") from None
        for connector, kind in comp["connectors"].items():
            var = info.variables.get(connector)
            if var is None:
                raise BadInput(f"{key}: Connector {connector!r}: the FMU has no variable of that name")
            if kind in _KIND_CAUSALITY and var.causality != _KIND_CAUSALITY[kind]:
                raise BadInput(f"{key}: Connector {connector!r} is of kind {kind} but the FMU variable is a "
                               f"{var.causality} (SSP 1.0: kind and causality must match)")


def _set_aside_signal_source(ssd: _Ssd, attrs: dict[str, Any]) -> None:
    """Our self-contained archives (`export-ssp --self-contained`) carry the disturbances twice: as
    a signal-source component for other tools and in the annotation's scenario. Our own run takes
    the scenario's: the component is set aside and its connections become the signal inputs, as in
    a plain archive, so the run equals the scenario's own (signals applied at the start time and
    recorded as columns)."""
    name = attrs.get("signalSource")
    if not name or name not in ssd.components:
        return
    del ssd.components[name]
    kept = []
    for se, sc, ee, ec in ssd.connections:
        if se == name:
            ssd.inputs.setdefault(sc, []).append(f"{ee}.{ec}")
        else:
            kept.append((se, sc, ee, ec))
    ssd.connections = kept


def _scenario(ssd: _Ssd, root: Path, overrides: list[str], scenario_file: Path | None) -> Scenario:
    _check_components(ssd, root)
    attrs, annotated = ssd.annotation()
    _set_aside_signal_source(ssd, attrs)
    params = ssd.parameters()
    run: dict[str, Any] = {k: annotated[k] for k in RUN_SECTIONS if k in annotated}
    experiment = dict(run.get("experiment") or {})
    experiment.update(ssd.default_experiment())
    if "stepSize" in attrs:
        experiment["step"] = _number(attrs["stepSize"], f"{ssd.where}: Annotation {ANNOTATION_TYPE}: stepSize")
    for name, spec in (run.get("disturbances") or {}).items():
        # Files the archive's own scenario names are the archive's files, never the machine's.
        for key in _file_keys(spec):
            spec[key] = str(_inside(root, spec[key], f"{ssd.where}: Annotation {ANNOTATION_TYPE}: "
                                                     f"disturbances.{name}.{key}"))
    if scenario_file is not None:
        doc = load_scenario_doc(scenario_file)  # its `extends:` merged in
        run.update({k: doc[k] for k in RUN_SECTIONS if k in doc and k not in ("name", "description")})
        experiment.update(doc.get("experiment") or {})
        for spec in (doc.get("disturbances") or {}).values():
            for key in _file_keys(spec):
                p = Path(str(spec[key]))  # the user's own file: relative to it, as for a YAML run
                spec[key] = str(p if p.is_absolute() else scenario_file.parent / p)
    if "step" not in experiment:
        # SSP 1.0 has no step size: take the smallest the FMUs suggest in their DefaultExperiment.
        defaults = [fmu_info(root / c["source"]).model_description.defaultExperiment
                    for c in ssd.components.values()]
        sizes = [_number(d.stepSize, f"{ssd.path}: {c['source']}: DefaultExperiment stepSize")
                 for d, c in zip(defaults, ssd.components.values(), strict=True)
                 if d is not None and d.stepSize is not None]
        if sizes:
            experiment["step"] = min(sizes)
    run["experiment"] = experiment
    components = {name: {"fmu": str(root / c["source"]), "parameters": params[name]}
                  for name, c in ssd.components.items()}
    if "record" not in run:
        run["record"] = {"variables": [f"{n}.{c}" for n, comp in ssd.components.items()
                                       for c, kind in comp["connectors"].items() if kind == "output"]}
    case = attrs.get("case", "default")
    # A case of our own scenario may record its own variables (e.g. a PID without TDE diagnostics).
    own = ((annotated.get("cases") or {}).get(case) or {}).get("record") if scenario_file is None else None
    doc = {
        "name": run.pop("name", "ssp" if name_problem(ssd.sys_name) else ssd.sys_name),
        **run,
        "components": components,
        "connections": [{"from": f"{se}.{sc}", "to": f"{ee}.{ec}"} for se, sc, ee, ec in ssd.connections],
        "inputs": {CONNECTOR_SIGNALS[k]: v for k, v in ssd.inputs.items() if v},
        "cases": {case: {} if own is None else {"record": own}},
    }
    doc = apply_overrides(doc, overrides, str(ssd.path))
    check_numbers(doc, str(ssd.path))
    try:
        model = ScenarioModel.model_validate(doc)
    except ValidationError as exc:
        err = format_validation(str(ssd.path), exc, model=ScenarioModel)
        if "experiment.st" in str(err):
            err = BadInput(f"{err}; SSP 1.0 carries stop in DefaultExperiment and no step: "
                           "pass --set experiment.stop=... / --set experiment.step=...")
        raise err from None
    scenario = Scenario(model, ssd.path)
    scenario._check_structure()
    return scenario
