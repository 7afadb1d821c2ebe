"""The variables the figures of merit read, resolved through the components' `map:`.

`analysis:` names its inputs in role terms (`plant.a_p`, `controller.Hhat`, ...; the defaults are
the built-in FMUs' names). When a component is an FMU with other names, `map:` says which of its
variables plays each role variable, so `plant.a_p` resolves to, say, `plant.acc_payload`. A metric
input that resolves to no variable of its FMU is refused before the run under the key that names
it, with what to set: a figure of merit never drops out of metrics.json unnoticed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.system import VarRef
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.signals import disturbances

#: analysis keys of the TDE error: the estimate, the inputs of the off-line H, and M̄' (a parameter)
TDE_KEYS = ("hhat", "vc_prime", "acceleration", "mbar_p")
#: the analysis keys read from the record (M̄' is a parameter, read from the case's values)
RECORDED = ("analysis.settling_signal", "analysis.payload_acceleration", "analysis.tde.hhat",
            "analysis.tde.vc_prime", "analysis.tde.acceleration")

Maps = Mapping[str, Mapping[str, str]]  # component -> {role variable name: the FMU's name}


def resolve(maps: Maps, ref: str) -> str:
    """`ref` ("component.variable") with a role variable name replaced by the FMU's name from `map:`."""
    r = VarRef.parse(ref)
    return f"{r.component}.{maps.get(r.component, {}).get(r.variable, r.variable)}"


def resolved(analysis: Any, maps: Maps) -> Any:
    """A copy of `analysis` (an AnalysisModel) with every variable reference resolved (`resolve`)."""
    update: dict[str, Any] = {k: resolve(maps, getattr(analysis, k)) for k in ("settling_signal",
                                                                              "payload_acceleration")}
    if analysis.tde is not None:
        update["tde"] = analysis.tde.model_copy(update={k: resolve(maps, getattr(analysis.tde, k))
                                                        for k in TDE_KEYS})
    return analysis.model_copy(update=update)


def inputs(analysis: Any, maps: Maps, components: list[str], spec: dict[str, dict[str, Any]],
           recorded: list[str]) -> dict[str, str]:
    """The resolved variables the figures of merit read, by the analysis key naming each.

    Only those that apply: the settling signal with a force disturbance (`spec`: the scenario's
    disturbances), the payload acceleration with base motion, the TDE inputs when the case records
    (`recorded`) the resolved estimate `tde.hhat`. A default naming a component the scenario does not
    have does not apply (no `plant`: no settling time); one the user wrote always does."""
    a = resolved(analysis, maps)
    chosen = analysis.model_fields_set
    out: dict[str, str] = {}

    def add(key: str, ref: str, explicit: bool) -> None:
        if explicit or VarRef.parse(ref).component in components:
            out[f"analysis.{key}"] = ref

    if disturbances.has_force(spec):
        add("settling_signal", a.settling_signal, "settling_signal" in chosen)
    if disturbances.has_base_motion(spec):
        add("payload_acceleration", a.payload_acceleration, "payload_acceleration" in chosen)
    if a.tde is not None and a.tde.hhat in recorded:
        for key in TDE_KEYS:
            add(f"tde.{key}", getattr(a.tde, key), True)
    return out


def check(where: str, analysis: Any, found: dict[str, str], infos: dict[str, FmuInfo]) -> None:
    """Refuse a metric input (`inputs`) that is no variable of its FMU, under its analysis key."""
    for key, ref in found.items():
        r = VarRef.parse(ref)
        part = key.removeprefix("analysis.")
        written = getattr(analysis.tde, part[4:]) if part.startswith("tde.") else getattr(analysis, part)
        via = "" if written == ref else f" ({written} through map:)"
        if r.component not in infos:
            raise BadInput(f"{where}: {key}: {ref}: no component named {r.component!r} "
                           f"(components: {', '.join(infos)})")
        if r.variable in infos[r.component].variables:
            continue
        try:
            infos[r.component].variable(r.variable)
        except BadInput as exc:
            role = VarRef.parse(written).variable
            fix = f"set {key} to the FMU's name for it" + (
                "" if part == "tde.mbar_p" else f", or map {role} to it in components.{r.component}.map")
            raise BadInput(f"{where}: {key}: {ref}{via}: {exc}; {fix}") from None
