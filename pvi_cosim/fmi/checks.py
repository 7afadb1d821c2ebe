"""Static checks of a `System` against its FMUs' model descriptions (no binary is loaded)."""

from __future__ import annotations

from pathlib import Path

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import System, VarRef
from pvi_cosim.core.units import compatible
from pvi_cosim.fmi.fmu import FmuInfo, coerce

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


def check_system(system: System, infos: dict[str, FmuInfo], where: str = "") -> None:
    """Raise BadInput for unknown components or variables, wrong causalities, unit mismatches.

    `where` prefixes every message (the scenario file), so each error is one self-contained line.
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
        src = var(conn.source, f"connections[{i}].from")
        dst = var(conn.target, f"connections[{i}].to")
        if src.causality != "output":
            raise BadInput(f"{prefix}connections[{i}].from: {conn.source} is a {src.causality}, "
                           "not an output; connect an output to an input")
        if dst.causality != "input":
            raise BadInput(f"{prefix}connections[{i}].to: {conn.target} is a {dst.causality}, "
                           "not an input; connect an output to an input")
        if src.type != "Real" or dst.type != "Real":
            raise BadInput(f"{prefix}connections[{i}]: only Real variables can be connected "
                           f"({conn.source} is {src.type}, {conn.target} is {dst.type})")
        if not compatible(src.unit, dst.unit):
            raise BadInput(f"{prefix}connections[{i}]: unit mismatch: {conn.source} is in {src.unit}, "
                           f"{conn.target} in {dst.unit}; insert a scaling or fix the mapping")
    targets: dict[VarRef, str] = {}
    for i, conn in enumerate(system.connections):
        if conn.target in targets:
            raise BadInput(f"{prefix}connections[{i}].to: {conn.target} is already driven by "
                           f"{targets[conn.target]}; an input takes one source")
        targets[conn.target] = f"connections[{i}]"
    for signal, refs in system.inputs.items():
        for ref in refs:
            dst = var(ref, f"inputs.{signal}")
            if dst.causality != "input":
                raise BadInput(f"{prefix}inputs.{signal}: {ref} is a {dst.causality}, not an input")
            if ref in targets:
                raise BadInput(f"{prefix}inputs.{signal}: {ref} is already driven by {targets[ref]}")
            targets[ref] = f"inputs.{signal}"
    for comp in system.components:
        for pname, value in comp.parameters.items():
            v = var(VarRef(comp.name, pname), f"components.{comp.name}.parameters.{pname}")
            if v.causality not in ("parameter", "input") and v.variability != "tunable":
                raise BadInput(f"{prefix}components.{comp.name}.parameters.{pname}: {comp.name}.{pname} is "
                               f"a {v.causality} and cannot be set")
            try:
                coerce(v, value)
            except BadInput as exc:
                raise BadInput(f"{prefix}components.{comp.name}.parameters.{pname}: {exc}") from None
    if system.order is not None:
        names = [c.name for c in system.components]
        if sorted(system.order) != sorted(names):
            raise BadInput(f"{prefix}experiment.order: must list each component once ({', '.join(names)})")
