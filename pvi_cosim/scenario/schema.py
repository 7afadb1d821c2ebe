"""Scenario files: YAML -> validated `Scenario` -> one `System` and run settings per case.

Validation happens in layers, all before any FMU binary is loaded: YAML syntax (duplicate keys
refused), the pydantic schema (unknown keys, types, ranges), files, then the FMUs' model
descriptions (variables, causalities, units; see checks.py). Every failure is a `BadInput` whose
message is one line: `<file>: <key path>: <what is wrong>`.
"""

from __future__ import annotations

import copy
import difflib
import math
import re
import types
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.limits import MAX_DEPTH, name_problem, number_problem, whole_steps
from pvi_cosim.core.system import Component, Connection, SolverOptions, System, VarRef
from pvi_cosim.core.timegrid import TimeGrid, rate
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.fmi.roles import check_role
from pvi_cosim.scenario import extends, metric_inputs
from pvi_cosim.scenario.extends import Replace
from pvi_cosim.toolchain.build import BUILTIN, builtin_path
from pvi_cosim.toolchain.native import NATIVE, native_path

#: External signal names a scenario can route to FMU inputs (see disturbances.py).
SIGNALS = ("force", "base_displacement", "base_velocity", "base_acceleration")

#: A scenario is a few kB (the largest shipped one is 4 kB); data belongs in CSV records.
MAX_FILE_BYTES = 1_000_000
#: Nodes a scenario may hold once every YAML alias is expanded: anchors let a 1 kB file stand for
#: 10^9 nodes ("billion laughs"), which any code walking the document would then visit.
MAX_EXPANDED_NODES = 1_000_000
#: Values a scenario file may write out (no aliases): counted from the text before it is parsed, so
#: a large file of plain numbers is refused at once and for what it is.
MAX_VALUES = 100_000


def _not_bool(value: Any) -> Any:
    # YAML 1.1 reads yes/no/on/off as booleans, and pydantic would take True as 1.0: refuse it.
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got the boolean {value}")
    return value


#: Most communication steps one run may take.
MAX_STEPS = 50_000_000

Finite = Annotated[float, BeforeValidator(_not_bool), Field(allow_inf_nan=False)]
Count = Annotated[int, BeforeValidator(_not_bool)]
Scalar = bool | int | float | str


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def _check_ref(value: str) -> str:
    try:
        VarRef.parse(value)
    except ValueError as exc:
        raise ValueError(str(exc)) from None
    return value


class SolverModel(_Strict):
    method: Literal["cvode", "euler", "rk4"] = Field(default="cvode", description="the integrator of a "
                                                     "model-exchange component (docs/model-exchange.md)")
    rtol: Annotated[Finite, Field(gt=0)] | None = None
    atol: Annotated[Finite, Field(gt=0)] | None = None
    max_step: Annotated[Finite, Field(gt=0)] | None = None


class ComponentModel(_Strict):
    fmu: str = Field(min_length=1, description="built-in FMU name or path to a .fmu (relative to the file)")
    interface: Literal["auto", "co-simulation", "model-exchange"] = Field(
        default="auto", description="auto: co-simulation when the FMU has it, else model exchange")
    solver: SolverModel = Field(default_factory=SolverModel, description="model exchange only")
    role: Literal["plant", "controller", "levelling"] | None = Field(
        default=None, description="checked by roles.check_role")
    map: dict[str, str] = Field(default_factory=dict, description="role variable name -> the FMU's name")
    parameters: dict[str, Scalar] = Field(default_factory=dict)
    step: float | None = Field(default=None, gt=0, allow_inf_nan=False,
                               description="its communication step [s]: a whole multiple of experiment.step")
    isolation: Literal["in-process", "process", "wine"] | None = Field(
        default=None, description="where the FMU runs: our process, a server process of ours, or the win64 "
        "binary under wine (default: our process, or wine for an FMU with win64 binaries only)")

    @field_validator("parameters")
    @classmethod
    def _finite(cls, params: dict[str, Scalar]) -> dict[str, Scalar]:
        for k, v in params.items():
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{k}: value must be finite")
        return params


class CaseComponentModel(_Strict):
    fmu: str | None = Field(default=None, min_length=1)
    map: dict[str, str] | None = None  # replaces the component's map (for a replacement FMU)
    parameters: dict[str, Scalar] = Field(default_factory=dict)


class ConnectionModel(_Strict):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)
    source: str = Field(alias="from")
    to: str
    convert: Literal["round", "real"] | None = Field(
        default=None, description="round: a float drives an integer/Boolean input; real: the reverse")
    scale: Finite | None = Field(default=None, description="factor on a float value (e.g. 0.001 from mm to m)")

    @field_validator("scale")
    @classmethod
    def _nonzero(cls, v: float | None) -> float | None:
        if v == 0:
            raise ValueError("scale: must not be 0")
        return v

    _v_source = field_validator("source", "to")(lambda cls, v: _check_ref(v))


class InputsModel(_Strict):
    """The four PVI signals, and `<table disturbance>.<column>` keys routing a table's columns."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    force: list[str] = Field(default_factory=list)
    base_displacement: list[str] = Field(default_factory=list)
    base_velocity: list[str] = Field(default_factory=list)
    base_acceleration: list[str] = Field(default_factory=list)

    @model_validator(mode="before")
    @classmethod
    def _table_columns(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = {}
        for key, v in data.items():
            refs = [v] if isinstance(v, str) else v
            if key not in SIGNALS:
                dist, sep, column = str(key).partition(".")
                if not (sep and dist and column):
                    raise ValueError(f"{key}: unknown signal; inputs are {', '.join(SIGNALS)} or "
                                     "<table disturbance>.<column>")
                if not isinstance(refs, list) or not all(isinstance(r, str) for r in refs):
                    raise ValueError(f"{key}: expected component.variable or a list of them")
                refs = [_check_ref(r) for r in refs]
            out[key] = refs
        return out

    @field_validator("force", "base_displacement", "base_velocity", "base_acceleration")
    @classmethod
    def _refs(cls, v: list[str]) -> list[str]:
        return [_check_ref(x) for x in v]

    def routes(self) -> dict[str, list[str]]:
        """Every routed signal: the PVI signals first (in SIGNALS order), then the table columns."""
        out = {s: list(getattr(self, s)) for s in SIGNALS if getattr(self, s)}
        out.update({k: list(v) for k, v in (self.model_extra or {}).items()})
        return out


class ExperimentModel(_Strict):
    start: Finite = 0.0
    stop: Finite
    step: Finite = Field(default=1e-3, gt=0)
    algorithm: Literal["sampled", "jacobi"] = "sampled"
    order: list[str] | None = None
    step_timeout: Finite | None = Field(default=None, gt=0, le=86400,
                                        description="seconds a macro step may take before the run is aborted")
    tolerance: Finite | None = Field(default=None, gt=0, description="relative tolerance for every FMU "
                                     "(default: each FMU's DefaultExperiment tolerance)")

    @model_validator(mode="after")
    def _span(self) -> ExperimentModel:
        if self.stop <= self.start:
            raise ValueError(f"stop ({self.stop:g}) must be after start ({self.start:g})")
        n = whole_steps(self.stop - self.start, self.step, MAX_STEPS)
        if n is None or n > MAX_STEPS:
            raise ValueError(f"{(self.stop - self.start) / self.step:.3g} steps is more than the 50 million a run "
                             "may take")
        if n < 1 or abs(n * self.step - (self.stop - self.start)) > 1e-9 * max(1.0, self.stop - self.start):
            raise ValueError(f"step {self.step:g} s does not divide [{self.start:g}, {self.stop:g}] into whole steps")
        return self


class RecordModel(_Strict):
    interval: Finite | None = Field(default=None, gt=0)
    variables: list[str] = Field(default_factory=list)
    formats: list[Literal["csv", "mat", "mf4", "parquet"]] | None = Field(
        default=None, min_length=1, description="result files (docs/scenarios.md); default csv")

    _v = field_validator("variables")(lambda cls, v: [_check_ref(x) for x in v])


class TdeModel(_Strict):
    hhat: str = "controller.Hhat"
    vc_prime: str = "controller.Vc_prime"
    acceleration: str = "plant.a_p"
    mbar_p: str = "controller.Mbar_p"


class AnalysisModel(_Strict):
    payload_acceleration: str = "plant.a_p"
    settling_signal: str = "plant.a_p"
    transient: Finite = Field(default=10.0, ge=0, description="seconds discarded before spectra")
    resolution: Finite = Field(default=0.2, gt=0)
    averages: Count | None = Field(default=50, gt=0)
    peak_f_max: Finite | None = Field(default=None, gt=0, description="Hz: the transmissibility peak is sought "
                                      "below this (a band-limited record has no ground motion above its band)")
    tde: TdeModel | None = Field(default_factory=TdeModel)


class SaturationModel(_Strict):
    limit: Finite = Field(gt=0, description="the actuator's limit; |value| >= limit counts as saturated")
    max_fraction: Finite = Field(gt=0, le=1, description="largest share of a window it may sit at its limit")
    window: Finite = Field(gt=0, description="s, length of the sliding window")


class CaseModel(_Strict):
    description: str | None = None
    expect: Literal["ok", "unstable"] = Field(
        default="ok", description="'unstable': the case demonstrates an instability; that outcome is not an error")
    components: dict[str, CaseComponentModel] = Field(default_factory=dict)
    record: list[str] | None = Field(default=None, description="replaces record.variables for this case")

    _v_record = field_validator("record")(lambda cls, v: None if v is None else [_check_ref(x) for x in v])


def _check_name(value: str) -> str:
    problem = name_problem(value)
    if problem:
        raise ValueError(problem)
    return value


def _check_names(mapping: dict[str, Any]) -> dict[str, Any]:
    for key in mapping:
        _check_name(key)
    return mapping


PathName = Annotated[str, AfterValidator(_check_name)]


class ScenarioModel(_Strict):
    name: PathName
    description: str | None = None
    components: dict[str, ComponentModel] = Field(min_length=1)
    connections: list[ConnectionModel] = Field(default_factory=list)
    disturbances: dict[str, dict[str, Any]] = Field(default_factory=dict)
    inputs: InputsModel = Field(default_factory=InputsModel)
    experiment: ExperimentModel
    record: RecordModel = Field(default_factory=RecordModel)
    limits: dict[str, tuple[Finite, Finite]] = Field(default_factory=dict)
    saturation: dict[str, SaturationModel] = Field(default_factory=dict)
    analysis: AnalysisModel = Field(default_factory=AnalysisModel)
    cases: dict[str, CaseModel] = Field(default_factory=lambda: {"default": CaseModel()})
    fmu_logging: dict[str, bool | Literal["on", "off"] | list[str]] = Field(
        default_factory=dict, description="component -> on/off or log categories (default: off)")

    @field_validator("cases")
    @classmethod
    def _case_names(cls, cases: dict[str, CaseModel]) -> dict[str, CaseModel]:
        import re

        for name in cases:
            if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
                raise ValueError(f"case name {name!r} may hold only letters, digits, _ and -")
        if not cases:
            raise ValueError("at least one case is needed")
        return cases

    _v_names = field_validator("components")(lambda cls, v: _check_names(v))

    @field_validator("disturbances")
    @classmethod
    def _kinds(cls, d: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
        _check_names(d)  # a CSV record's name becomes part of a file name in an exported SSP
        for name, spec in d.items():
            if not isinstance(spec, dict) or "kind" not in spec:
                raise ValueError(f"{name}: each disturbance needs a 'kind'")
        return d


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate mapping keys instead of silently keeping the last."""


def _construct_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":
            continue  # `<<: *anchor` is merged by SafeLoader.construct_mapping; it has no constructor
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, f"a mapping key must be a plain value, not a {type(key).__name__} "
                "", key_node.start_mark) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


def _construct_replace(loader: _UniqueKeyLoader, node: yaml.Node) -> Replace:
    if not isinstance(node, yaml.MappingNode):
        raise yaml.constructor.ConstructorError(
            None, None, "!replace tags a mapping ({key: value, ...}); a list or value replaces the parent's anyway",
            node.start_mark)
    return Replace(_construct_mapping(loader, node, deep=True))


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_UniqueKeyLoader.add_constructor("!replace", _construct_replace)  # extends.py: no merge with the parent
# YAML 1.1 (PyYAML) reads `1e5`, `1.0e308` and `.5e3` as strings (its floats need a dot and a signed
# exponent), which would slip past the number rule and reach an FMU as text: read every YAML 1.2
# float spelling as a float. Integers keep their own resolver, which is tried first.
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:\.[0-9]+|[0-9][0-9_]*(?:\.[0-9_]*)?)(?:[eE][-+]?[0-9]+)?$"),
    list("-+.0123456789"))


def _without_sexagesimal(rx: re.Pattern[str]) -> re.Pattern[str]:
    # PyYAML writes one alternative a line (verbose pattern); the last one also closes the group
    lines = [(")$" if line.endswith(")$") else "") if "(?::" in line else line for line in rx.pattern.split("\n")]
    return re.compile("\n".join(lines), rx.flags)


# YAML 1.1 also reads `1:30` as 90 (base 60), so `--set experiment.stop=1:30` would run for 90 s:
# the int and float resolvers lose their sexagesimal forms (YAML 1.2 has none); `1:30` is text.
_UniqueKeyLoader.yaml_implicit_resolvers = {
    first: [(tag, _without_sexagesimal(rx) if tag in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float") else rx)
            for tag, rx in resolvers]
    for first, resolvers in _UniqueKeyLoader.yaml_implicit_resolvers.items()}


def parse_value(text: str) -> Any:
    """One value as the scenario reader reads it (`--set`; YAML 1.2 numbers, no base 60); the text
    itself when it is not YAML."""
    try:
        return _parse(text) if text.strip() else ""
    except yaml.YAMLError:
        return text


class RefusedYaml(yaml.YAMLError):
    """Well-formed YAML that pvi-cosim will not expand or walk (too large, recursive, too deep)."""

    def __init__(self, key: str, problem: str, mark: yaml.Mark) -> None:
        super().__init__(f"{key or 'top level'}: {problem}")
        self.key = key  # where in the document, e.g. "disturbances.blow.times[3]"
        self.problem = problem
        self.problem_mark = mark


def _check_expansion(root: yaml.Node, limit: int = MAX_EXPANDED_NODES) -> None:
    """Refuse a node graph whose alias expansion exceeds `limit` nodes, refers to itself or nests
    deeper than MAX_DEPTH; the message starts with the key path where it happens.

    Counts on the composed graph (aliases are shared node objects), once per distinct node, so the
    check itself is linear in the file however large the expansion would be."""
    size: dict[int, int] = {}
    active: set[int] = set()

    def refuse(path: str, problem: str, node: yaml.Node) -> None:
        path = re.sub(r"(\[\d+\]){4,}$", "[...]", path)  # a deep index chain says nothing more
        raise RefusedYaml(path, problem, node.start_mark)

    def count(node: yaml.Node, depth: int, path: str) -> int:
        if depth > MAX_DEPTH:
            refuse(path, f"nests deeper than {MAX_DEPTH} levels", node)
        key = id(node)
        if key in size:
            return size[key]
        if key in active:
            refuse(path, "an alias refers to the node that contains it", node)
        active.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            for i, child in enumerate(node.value):
                total += count(child, depth + 1, f"{path}[{i}]")
        elif isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else "?"
                total += count(k, depth + 1, path) + count(v, depth + 1, f"{path}.{name}" if path else name)
        if total > limit:
            refuse(path, f"aliases expand to more than {limit} values; write the values out instead", node)
        active.discard(key)
        size[key] = total
        return total

    count(root, 0, "")


def _parse(text: str) -> Any:
    # An upper bound of the values the text holds, counted before PyYAML (about 25 us per value)
    # sees it: every value is followed by a separator or a line end.
    rough = text.count(",") + text.count("\n")
    if rough > MAX_VALUES:
        raise RefusedYaml("", f"holds about {rough} values, more than the {MAX_VALUES} a scenario may; put "
                          "data in a CSV record (disturbance kind csv)", yaml.Mark("", 0, 0, 0, None, None))
    loader = _UniqueKeyLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def parse_yaml_text(text: str, where: str) -> Any:
    """Parse YAML text under every limit (values, aliases, depth, duplicate keys, YAML 1.2 floats);
    BadInput starting with `where` for every way it can fail."""
    if len(text) > MAX_FILE_BYTES:
        raise BadInput(f"{where}: {len(text)} characters is larger than a scenario may be ({MAX_FILE_BYTES})")
    try:
        return _parse(text)
    except RefusedYaml as exc:
        mark = exc.problem_mark
        raise BadInput(f"{where}: {exc} (line {mark.line + 1}, column {mark.column + 1})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise BadInput(f"{where}: invalid YAML{at}: {problem}") from None
    except RecursionError:
        raise BadInput(f"{where}: YAML nests deeper than {MAX_DEPTH} levels") from None


def load_scenario_doc(path: Path) -> dict[str, Any]:
    """A scenario file's mapping with its `extends:` chain merged in (pvi_cosim.scenario.extends)."""
    return extends.resolve(Path(path), load_yaml, frozenset([*BUILTIN, *NATIVE]))


def load_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping; BadInput naming the file for every way it can be unreadable."""
    if not path.exists():
        raise BadInput(f"{path}: scenario file not found")
    if not path.is_file():
        raise BadInput(f"{path}: is not a file")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise BadInput(f"{path}: {size} bytes is larger than a scenario may be ({MAX_FILE_BYTES})")
    raw = path.read_bytes()[:MAX_FILE_BYTES + 1]
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise BadInput(f"{path}: not UTF-8 text (line {line}, byte {exc.start}); save the file as UTF-8") from None
    doc = parse_yaml_text(text, str(path))
    if doc is None:
        raise BadInput(f"{path}: the file is empty; a scenario needs at least name, components and experiment")
    if not isinstance(doc, dict):
        raise BadInput(f"{path}: a scenario is a YAML mapping, got {type(doc).__name__}")
    return doc


def check_numbers(node: Any, where: str, path: str = "") -> None:
    """BadInput naming the key of the first NaN, infinity or absurdly large number in `node`."""
    if isinstance(node, dict):
        for k, v in node.items():
            check_numbers(v, where, f"{path}.{k}" if path else str(k))
    elif isinstance(node, list | tuple):
        for i, v in enumerate(node):
            check_numbers(v, where, f"{path}[{i}]")
    else:
        problem = number_problem(node)
        if problem:
            raise BadInput(f"{where}: {path or 'top level'}: {problem}")


def apply_overrides(doc: dict[str, Any], overrides: list[str], where: str) -> dict[str, Any]:
    """Apply `key.path=value` overrides (value parsed as YAML) to a copy of `doc`."""
    doc = copy.deepcopy(doc)
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise BadInput(f"--set {item!r}: expected key.path=value")
        parts = key.split(".")
        if len(parts) > MAX_DEPTH:
            raise BadInput(f"{where}: --set {key[:40]}...: a key path {len(parts)} levels deep; a scenario "
                           f"nests at most {MAX_DEPTH}")
        try:
            value = _parse(text) if text.strip() else ""
        except RefusedYaml as exc:  # expansion, recursion or depth: refuse, do not guess
            inner = exc.key if exc.key.startswith("[") or not exc.key else f".{exc.key}"
            raise BadInput(f"{where}: --set {key}{inner}: {exc.problem}") from None
        except RecursionError:
            raise BadInput(f"{where}: --set {key}: the value nests deeper than {MAX_DEPTH} levels") from None
        except yaml.YAMLError:
            value = text
        node: Any = doc
        for i, part in enumerate(parts):
            last = i == len(parts) - 1
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise BadInput(f"{where}: --set {key}: {'.'.join(parts[:i]) or 'top level'} "
                                   f"is a list; {part!r} is not an index in it")
                if last:
                    node[int(part)] = value
                else:
                    node = node[int(part)]
            elif isinstance(node, dict):
                if last:
                    node[part] = value
                else:
                    if part not in node or node[part] is None:
                        node[part] = {}
                    node = node[part]
            else:
                raise BadInput(f"{where}: --set {key}: {'.'.join(parts[:i])} is a value, not a mapping")
    return doc


def known_keys(model: type[BaseModel] | None, loc: tuple[Any, ...]) -> list[str]:
    """The keys `model` accepts at key path `loc` (dict keys and list indices stepped over), or []."""
    node: Any = model
    for part in loc:
        node = _unwrap(node)
        if isinstance(node, type) and issubclass(node, BaseModel):
            field = next((f for n, f in node.model_fields.items() if part in (n, f.alias)), None)
            if field is None:
                return []
            node = field.annotation
        elif get_origin(node) in (dict, list):
            node = get_args(node)[-1]  # `part` is a key or an index of it
        else:
            return []
    node = _unwrap(node)
    if not (isinstance(node, type) and issubclass(node, BaseModel)):
        return []
    return [f.alias or n for n, f in node.model_fields.items()]


def _unwrap(tp: Any) -> Any:
    """`tp` without Annotated[...] and `| None`."""
    while True:
        if get_origin(tp) is Annotated:
            tp = get_args(tp)[0]
        elif get_origin(tp) in (Union, types.UnionType) and type(None) in get_args(tp):
            rest = [a for a in get_args(tp) if a is not type(None)]
            if len(rest) != 1:
                return tp
            tp = rest[0]
        else:
            return tp


def format_validation(where: str, exc: ValidationError, reference: str = "docs/scenarios.md",
                      model: type[BaseModel] | None = None) -> BadInput:
    """One line for a pydantic error: the file, the key path, what is wrong (first error + a count)."""
    # An unknown key first: a misspelt key also leaves the one it meant missing, and the typo is the news.
    err = min(exc.errors(), key=lambda e: e["type"] != "extra_forbidden")
    loc = ".".join(str(p) for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        keys = known_keys(model, err["loc"][:-1])
        if model is ScenarioModel and len(err["loc"]) == 1:
            keys.append("extends")  # read (and removed) before validation, still a key of the file
        close = difflib.get_close_matches(str(err["loc"][-1]), keys, n=1)
        msg = f"unknown key; did you mean {close[0]}?" if close else \
            f"unknown key; check its spelling against {reference}"
    elif err["type"] == "missing":
        msg = "required key is missing"
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return BadInput(f"{where}: {loc or 'top level'}: {msg}{more}")


class Scenario:
    """A validated scenario file. `system(case)` gives the system each case runs."""

    def __init__(self, model: ScenarioModel, path: Path) -> None:
        self.model = model
        self.path = path
        self.where = str(path)
        self.overrides: list[str] = []

    @classmethod
    def load(cls, path: Path | str, overrides: list[str] | None = None) -> Scenario:
        path = Path(path)
        return cls.from_doc(load_scenario_doc(path), path, overrides)

    @classmethod
    def from_doc(cls, doc: dict[str, Any], path: Path, overrides: list[str] | None = None) -> Scenario:
        """Validate an already parsed scenario file `doc` (of `path`) with `overrides` applied."""
        doc = apply_overrides(doc, overrides or [], str(path))
        if "extends" in doc:  # resolved by load_scenario_doc; here only from --set or an unresolved doc
            raise BadInput(f"{path}: extends: is read from the file itself; --set cannot "
                           "change what a scenario extends")
        check_numbers(doc, str(path))
        try:
            model = ScenarioModel.model_validate(doc)
        except ValidationError as exc:
            raise format_validation(str(path), exc, model=ScenarioModel) from None
        scenario = cls(model, path)
        scenario.overrides = list(overrides or [])  # as given: run.json records them
        scenario._check_structure()
        return scenario

    @property
    def name(self) -> str:
        return self.model.name

    @property
    def cases(self) -> list[str]:
        return list(self.model.cases)

    def _check_structure(self) -> None:
        m = self.model
        names = set(m.components)
        for case_name, case in m.cases.items():
            for comp in case.components:
                if comp not in names:
                    raise BadInput(f"{self.where}: cases.{case_name}.components.{comp}: no such component "
                                   f"(components: {', '.join(names)})")
        if m.experiment.order is not None and sorted(m.experiment.order) != sorted(names):
            raise BadInput(f"{self.where}: experiment.order: must list each component once ({', '.join(names)})")
        for key in m.limits:
            _check_ref(key)
            low, high = m.limits[key]
            if low >= high:
                raise BadInput(f"{self.where}: limits.{key}: low {low:g} must be below high {high:g}")
        for key, sat in m.saturation.items():
            _check_ref(key)
            if sat.window < (m.record.interval or m.experiment.step):
                raise BadInput(f"{self.where}: saturation.{key}.window: {sat.window:g} s is shorter than one "
                               "recorded sample; give at least the record interval")
        interval, step = m.record.interval, m.experiment.step
        for name, comp in m.components.items():
            if comp.step is not None:
                try:
                    rate(comp.step, TimeGrid.of(m.experiment.start, m.experiment.stop, step), f"components.{name}.step")
                except BadInput as exc:
                    raise BadInput(f"{self.where}: {exc}") from None
        if interval is not None:
            stride = round(interval / step)
            if stride < 1 or abs(stride * step - interval) > 1e-9 * interval:
                raise BadInput(f"{self.where}: record.interval: {interval:g} s is not a whole multiple of "
                               f"experiment.step ({step:g} s)")
        for signal, refs in m.inputs.routes().items():
            for ref in refs:
                if VarRef.parse(ref).component not in names:
                    raise BadInput(f"{self.where}: inputs.{signal}: no component named {VarRef.parse(ref).component!r}")
            if signal not in SIGNALS:
                dist = signal.partition(".")[0]
                spec = m.disturbances.get(dist)
                if spec is None:
                    raise BadInput(f"{self.where}: inputs.{signal}: no disturbance named {dist!r}"
                                   f"{' (disturbances: ' + ', '.join(m.disturbances) + ')' if m.disturbances else ''}")
                if spec.get("kind") != "table":
                    raise BadInput(f"{self.where}: inputs.{signal}: disturbance {dist!r} is a {spec.get('kind')}; "
                                   "only a table disturbance offers columns")
        for comp in m.fmu_logging:
            if comp not in names:
                raise BadInput(f"{self.where}: fmu_logging.{comp}: no such component (components: {', '.join(names)})")

    def fmu_logging(self) -> dict[str, bool | list[str]]:
        """Per component: False, True or the log categories to switch on."""
        out: dict[str, bool | list[str]] = {}
        for comp, v in self.model.fmu_logging.items():
            out[comp] = (v == "on") if isinstance(v, str) else v
        return out

    def resolve_fmu(self, value: str, key: str) -> Path:
        """A built-in name (built on first use) or a path relative to the scenario file."""
        if value in BUILTIN:
            return builtin_path(value)
        if value in NATIVE:
            return native_path(value)
        path = Path(value)
        if not path.is_absolute():
            path = self.path.parent / path
        if path.suffix != ".fmu":
            raise BadInput(f"{self.where}: {key}: {value!r} is neither a built-in FMU "
                           f"({', '.join(sorted([*BUILTIN, *NATIVE]))}) nor a path to an .fmu file")
        if not path.is_file():
            what = "is a folder, not an FMU file" if path.is_dir() else "not found"
            raise BadInput(f"{self.where}: {key}: FMU file {path} {what}")
        from pvi_cosim.fmi.checks import fmu_info

        try:
            fmu_info(path)  # read (and cache) the model description now, so its errors name the key
        except BadInput as exc:
            raise BadInput(f"{self.where}: {key}: {exc}") from None
        return path

    def record_variables(self, case: str) -> list[str]:
        """The variables recorded in `case`: the case's own `record` list, else `record.variables`,
        plus those `saturation` watches and the figures of merit read (both read the record)."""
        return list(self.record_sources(case))

    def record_sources(self, case: str) -> dict[str, str]:
        """Each variable `record_variables` gives, with the key that asks for it."""
        own = self.model.cases[case].record
        out = dict.fromkeys(self.model.record.variables if own is None else own,
                            "record.variables" if own is None else f"cases.{case}.record")
        for name in self.model.saturation:
            out.setdefault(name, f"saturation.{name}")
        for key, ref in self.metric_inputs(case).items():
            if key in metric_inputs.RECORDED:
                out.setdefault(ref, key)
        return out

    def parameter_keys(self, case: str) -> dict[tuple[str, str], str]:
        """(component, parameter) -> its key, for the parameters `case` sets itself."""
        return {(comp, p): f"cases.{case}.components.{comp}.parameters.{p}"
                for comp, over in self.model.cases[case].components.items() for p in over.parameters}

    def component_maps(self, case: str | None) -> dict[str, dict[str, str]]:
        """Per component, its `map:` in `case` (a case's own `map:` replaces the component's)."""
        overlay = self.model.cases[case].components if case in self.model.cases else {}
        return {name: overlay[name].map if name in overlay and overlay[name].map is not None else comp.map
                for name, comp in self.model.components.items()}

    def analysis(self, case: str | None) -> AnalysisModel:
        """`analysis:` with its variable references resolved through `case`'s maps (metric_inputs.py)."""
        return metric_inputs.resolved(self.model.analysis, self.component_maps(case))

    def metric_inputs(self, case: str) -> dict[str, str]:
        """The resolved variables the figures of merit of `case` read, by analysis key (metric_inputs.py)."""
        m = self.model
        return metric_inputs.inputs(m.analysis, self.component_maps(case), list(m.components), m.disturbances,
                                    list(m.record.variables if m.cases[case].record is None else m.cases[case].record))

    def check_roles(self, case: str, infos: dict[str, FmuInfo]) -> None:
        """Check each component that declares a role against it (BadInput naming file, component, variables)."""
        overlay = self.model.cases[case].components
        for name, comp in self.model.components.items():
            if comp.role is None:
                continue
            mapping, key = comp.map, f"components.{name}"
            if name in overlay and overlay[name].map is not None:
                mapping, key = overlay[name].map, f"cases.{case}.components.{name}"
            check_role(infos[name], comp.role, mapping, f"{self.where}: {key}")

    def system(self, case: str) -> System:
        """The system of `case`: the scenario's components with the case's replacements and parameters."""
        m = self.model
        if case not in m.cases:
            raise BadInput(f"{self.where}: no case {case!r} (cases: {', '.join(m.cases)})")
        overlay = m.cases[case].components
        components = []
        for name, comp in m.components.items():
            fmu_value, key = comp.fmu, f"components.{name}.fmu"
            params = dict(comp.parameters)
            if name in overlay:
                if overlay[name].fmu is not None:
                    fmu_value, key = overlay[name].fmu, f"cases.{case}.components.{name}.fmu"
                    params = {}  # a replaced FMU does not inherit parameters meant for another
                params.update(overlay[name].parameters)
            components.append(Component(name, self.resolve_fmu(fmu_value, key), params, comp.step,
                                        interface=comp.interface,
                                        solver=SolverOptions(**comp.solver.model_dump()),
                                        isolation=comp.isolation))
        connections = [Connection(VarRef.parse(c.source), VarRef.parse(c.to), c.convert, c.scale)
                       for c in m.connections]
        inputs = {s: [VarRef.parse(r) for r in refs] for s, refs in m.inputs.routes().items()}
        return System(components, connections, inputs, order=m.experiment.order)
