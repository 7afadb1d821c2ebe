"""The plant, controller and levelling roles of docs/interfaces.md, and the check of a component against its role.

A scenario component may declare `role: plant` or `role: controller` and a `map:` from role variable
names to the FMU's own names (unmapped role variables are looked up under their role name). Before
any FMU is instantiated, every required role variable must exist in the FMU with the role's
causality and a compatible unit (pvi_cosim.core.si_units: SI exponents and factor, with the FMU's
own UnitDefinitions); an optional (diagnostic) variable is
checked when the FMU has it or the map names it. tests/test_roles.py keeps this table and the
document's tables equal.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from pvi_cosim.core import si_units
from pvi_cosim.core.errors import BadInput
from pvi_cosim.fmi.fmu import FmuInfo

UP = "positive upward"
INFLOW = "positive = air into the chamber"


@dataclass(frozen=True)
class RoleVariable:
    name: str
    causality: str  # input or output, seen from the FMU taking the role
    unit: str
    required: bool
    sign: str
    meaning: str


def _table(*rows: tuple[str, str, str, bool, str, str]) -> dict[str, RoleVariable]:
    return {r[0]: RoleVariable(*r) for r in rows}


ROLES: dict[str, dict[str, RoleVariable]] = {
    "plant": _table(
        ("V_valve", "input", "V", True, INFLOW,
         "servo-valve command voltage (saturated at ±valve_limit inside the plant)"),
        ("x_base", "input", "m", True, UP, "base (ground) displacement"),
        ("v_base", "input", "m/s", True, UP, "base velocity"),
        ("a_base", "input", "m/s2", True, UP, "base acceleration"),
        ("F_d", "input", "N", True, UP, "direct disturbance force on the payload"),
        ("acc_sensor", "output", "V", True, UP, "payload accelerometer voltage (sensitivity, noise, ADC)"),
        ("a_p", "output", "m/s2", True, UP, "true payload acceleration"),
        ("v_p", "output", "m/s", True, UP, "payload velocity"),
        ("x_p", "output", "m", True, UP, "payload displacement from static equilibrium"),
        ("P_chamber", "output", "Pa", False, "absolute", "absolute chamber pressure"),
        ("mdot", "output", "kg/s", False, INFLOW, "air mass flow into the chamber"),
        ("F_diaphragm", "output", "N", False, UP, "force of the diaphragm on the payload"),
        ("m_gas", "output", "kg", False, "absolute", "air mass in the chamber"),
        ("x_rel", "output", "m", False, UP,
         "payload height above the base, x_p − x_base (the levelling sensor's quantity)"),
    ),
    "controller": _table(
        ("acc_sensor", "input", "V", True, UP, "payload accelerometer voltage"),
        ("V_valve", "output", "V", True, INFLOW, "valve command, held by the plant over the next step"),
        ("Hhat", "output", "V", False, INFLOW, "time-delay estimate of the net uncertainty H (eq. 19/29)"),
        ("u", "output", "V", False, INFLOW, "injected desired dynamics term M̄'(−K_D v̇ − K_P v)"),
        ("Vc_prime", "output", "V", False, INFLOW, "V'_c of eq. (23), valve-lag-free command"),
        ("v_est", "output", "m/s", False, UP, "velocity estimate (modified integration 1/(s+a))"),
        ("a_est", "output", "m/s2", False, UP, "acceleration from the sensor voltage"),
        ("jerk_est", "output", "m/s3", False, UP, "jerk estimate (backward difference)"),
        ("V_level", "input", "V", False, INFLOW, "height-levelling command, added to the valve command"),
    ),
    "levelling": _table(
        ("x_meas", "input", "m", True, UP, "payload height from the displacement sensor"),
        ("V_level", "output", "V", True, INFLOW, "levelling command for the next step, added by the controller"),
        ("x_filtered", "output", "m", False, UP, "low-pass filtered height"),
    ),
}


def check_role(info: FmuInfo, role: str, mapping: Mapping[str, str], where: str) -> None:
    """Raise BadInput if the FMU of `info` cannot take `role` under `mapping` (role name -> FMU name).

    `where` names the scenario file and component key, e.g. "hammer.yaml: components.plant".
    """
    if role not in ROLES:
        raise BadInput(f"{where}.role: unknown role {role!r}; roles are {', '.join(ROLES)}")
    table = ROLES[role]
    fmu = info.path.name
    for key in mapping:
        if key not in table:
            raise BadInput(f"{where}.map.{key}: {key!r} is not a variable of the {role} role "
                           f"(its variables: {', '.join(table)}); see docs/interfaces.md")
    for name, rv in table.items():
        explicit = name in mapping
        fmu_name = mapping.get(name, name)
        var = info.variables.get(fmu_name)
        what = f"role {role} variable {name} ({rv.causality}, {rv.unit})"
        if var is None:
            if not (rv.required or explicit):
                continue
            hint = (f"fix map.{name}" if explicit else
                    f"add `map: {{{name}: <the FMU's name for it>}}` to the component")
            raise BadInput(f"{where}: {what}: {fmu} has no variable {fmu_name!r}; {hint}")
        if var.causality != rv.causality:
            raise BadInput(f"{where}: {what}: FMU variable {fmu_name!r} of {fmu} has causality {var.causality}, "
                           f"not {rv.causality}; map {name} to an {rv.causality} of the FMU")
        if var.fmi.kind != "float":
            raise BadInput(f"{where}: {what}: FMU variable {fmu_name!r} of {fmu} is {var.type}, not Real; "
                           f"map {name} to a Real {rv.causality}")
        if not si_units.compare(rv.unit, var.unit, None, info.units).ok:
            raise BadInput(f"{where}: {what}: FMU variable {fmu_name!r} of {fmu} is in {var.unit}, "
                           f"not {rv.unit}; map {name} to a variable in {rv.unit} or put a scaling FMU between")
