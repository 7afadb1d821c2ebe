"""Static checks of a `System` against its FMUs' model descriptions (no binary is loaded)."""

from __future__ import annotations

from pathlib import Path

from pvi_cosim.core import si_units
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.fmi.fmu import FmuInfo, Variable, coerce
from pvi_cosim.fmi.types import connection_rule

_INFO_CACHE: dict[tuple[str, int, int], FmuInfo] = {}


def fmu_info(path: Path) -> FmuInfo:
    """The model description of `path`, read once per file version (scenario checks, the runner and
    the master all ask for it; parsing the zipped XML each time would triple the start-up work)."""
    path = Path(path)
    if not path.is_file():
        return FmuInfo(path)  # raises the file-not-found BadInput
    stat = path.stat()
    key = (str(path.resolve()), stat.st_mtime_ns, stat.st_size)
    if key not in _INFO_CACHE:
        _INFO_CACHE[key] = FmuInfo(path)
    return _INFO_CACHE[key]


def load_infos(system: System) -> dict[str, FmuInfo]:
    """Read every component's model description."""
    return {c.name: fmu_info(c.fmu) for c in system.components}


def check_system(system: System, infos: dict[str, FmuInfo], where: str = "",
                 param_keys: dict[tuple[str, str], str] | None = None) -> None:
    """Raise BadInput for unknown components or variables, wrong causalities, unit mismatches.

    `where` prefixes every message (the scenario file), so each error is one self-contained line.
    `param_keys`: (component, parameter) -> the key that set it, when not `components.<c>.parameters.<p>`
    (a case's overlay), so the message names the key the user wrote.
    """
    prefix = f"{where}: " if where else ""

    def var(ref: VarRef, key: str):  # noqa: ANN202 - local helper
        if ref.component not in infos:
            raise BadInput(f"{prefix}{key}: no component named {ref.component!r} "
                           f"(components: {', '.join(infos)})")
        try:
            return infos[ref.component].variable(ref.variable)
        except BadInput as exc:
            raise BadInput(f"{prefix}{key}: component {ref.component!r}: {exc}") from None

    for i, conn in enumerate(system.connections):
        src = var(conn.source, f"connections.{i}.from")
        dst = var(conn.target, f"connections.{i}.to")
        _check_connection(conn, src, dst, infos, f"{prefix}connections.{i}")
    targets: dict[VarRef, str] = {}
    for i, conn in enumerate(system.connections):
        if conn.target in targets:
            raise BadInput(f"{prefix}connections.{i}.to: {conn.target} is already driven by "
                           f"{targets[conn.target]}; an input takes one source")
        targets[conn.target] = f"connections.{i}"
    for signal, refs in system.inputs.items():
        for ref in refs:
            dst = var(ref, f"inputs.{signal}")
            if dst.causality != "input":
                raise BadInput(f"{prefix}inputs.{signal}: {ref} is a {dst.causality}, not an input")
            if dst.array or not dst.fmi.recordable:
                raise BadInput(f"{prefix}inputs.{signal}: {ref} is {'an array' if dst.array else dst.type}; "
                               "signals drive scalar float, integer and Boolean inputs")
            if "." not in signal and dst.fmi.kind != "float":
                raise BadInput(f"{prefix}inputs.{signal}: {ref} is {dst.type}; the {signal} signal drives "
                               "float inputs (Real, Float64, Float32)")
            if ref in targets:
                raise BadInput(f"{prefix}inputs.{signal}: {ref} is already driven by {targets[ref]}")
            targets[ref] = f"inputs.{signal}"
    for comp in system.components:
        check_unit_kind(comp, infos[comp.name], f"{prefix}components.{comp.name}")
        for pname, value in comp.parameters.items():
            pkey = (param_keys or {}).get((comp.name, pname), f"components.{comp.name}.parameters.{pname}")
            v = var(VarRef(comp.name, pname), pkey)
            if v.causality not in ("parameter", "input") and v.variability != "tunable":
                raise BadInput(f"{prefix}{pkey}: {comp.name}.{pname} is a {v.causality} and cannot be set")
            try:
                coerce(v, value)
            except BadInput as exc:
                raise BadInput(f"{prefix}{pkey}: {exc}") from None
    if system.order is not None:
        names = [c.name for c in system.components]
        if sorted(system.order) != sorted(names):
            raise BadInput(f"{prefix}experiment.order: must list each component once ({', '.join(names)})")


def _check_connection(conn: Connection, src: Variable, dst: Variable, infos: dict[str, FmuInfo], key: str) -> None:
    """Causality, type rules (fmi.types.connection_rule) and units (SI definitions) of one connection."""
    if src.causality != "output":
        raise BadInput(f"{key}.from: {conn.source} is a {src.causality}, not an output; connect an output to an input")
    if dst.causality != "input":
        raise BadInput(f"{key}.to: {conn.target} is a {dst.causality}, not an input; connect an output to an input")
    for ref, v, end in ((conn.source, src, "from"), (conn.target, dst, "to")):
        if v.array:
            raise BadInput(f"{key}.{end}: {ref} is an array variable; only scalars can be connected")
    try:
        connection_rule(src.fmi, dst.fmi, conn.convert, conn.scale, key)
    except ValueError as exc:
        raise BadInput(f"{key}: {conn.source} ({src.type}) -> {conn.target} ({dst.type}): {exc}") from None
    if src.fmi.kind != "float" or dst.fmi.kind != "float":
        return
    match = si_units.compare(src.unit, dst.unit, infos[conn.source.component].units,
                             infos[conn.target.component].units)
    what = f"unit mismatch: {conn.source} is in {src.unit}, {conn.target} in {dst.unit}"
    if match.kind == "factor":
        if conn.scale is None:
            raise BadInput(f"{key}: {what} ({match.detail}); add `scale: {match.factor:.12g}` to the connection")
        if abs(conn.scale - match.factor) > 1e-9 * abs(match.factor):
            raise BadInput(f"{key}.scale: {conn.scale:.12g} does not convert {src.unit} to {dst.unit} "
                           f"({match.detail})")
    elif match.kind == "unknown" and conn.scale is None:
        raise BadInput(f"{key}: {what} ({match.detail}); fix the unit, or give `scale:` to accept it as it is")
    elif match.kind in ("mismatch", "offset"):
        raise BadInput(f"{key}: {what} ({match.detail}); insert a scaling or fix the mapping")


def check_unit_kind(comp: Component, info: FmuInfo, key: str) -> None:
    """The component's interface exists in its FMU and its solver options can work; BadInput under `key`."""
    from pvi_cosim.fmi.me_unit import check_solver

    try:
        interface = info.interface(comp.interface)
    except BadInput as exc:
        raise BadInput(f"{key}.interface: {str(exc).partition(': ')[2]}: use interface: auto") from None
    if interface == "model-exchange":
        check_solver(comp.solver, f"{key}.solver")
