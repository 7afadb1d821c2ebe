"""The role contract: docs/interfaces.md and pvi_cosim/roles.py agree; the master refuses a component
that cannot take its declared role, with one line naming file, component, role variable and FMU variable."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pvi_cosim.core.errors import BadInput
from pvi_cosim.fmi.roles import ROLES
from pvi_cosim.scenario.prepare import prepare
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain import native

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
NATIVE = SCENARIOS / "hammer_native.yaml"

needs_cc = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native FMUs")


def _doc_tables() -> dict[str, list[tuple[str, ...]]]:
    text = (ROOT / "docs" / "interfaces.md").read_text()
    tables: dict[str, list[tuple[str, ...]]] = {}
    for role, heading in (("plant", "## Plant role"), ("controller", "## Controller role"),
                          ("levelling", "## Levelling role")):
        section = text[text.index(heading):]
        rows = [line for line in section.splitlines()[1:] if line.startswith("| `")]
        # the table is the first run of rows after the heading
        block = section[section.index("| variable"):].split("\n\n")[0].splitlines()[2:]
        assert rows[: len(block)] == block
        tables[role] = [tuple(c.strip().replace("`", "") for c in line.strip("|").split("|")) for line in block]
    return tables


def test_doc_tables_equal_role_definitions() -> None:
    tables = _doc_tables()
    assert set(tables) == set(ROLES)
    for role, rows in tables.items():
        code = [(v.name, v.causality, v.unit, "yes" if v.required else "no", v.sign, v.meaning)
                for v in ROLES[role].values()]
        assert rows == code, role


def test_required_minimum() -> None:
    required = {role: {n for n, v in t.items() if v.required} for role, t in ROLES.items()}
    assert required["plant"] == {"V_valve", "x_base", "v_base", "a_base", "F_d", "acc_sensor", "a_p", "v_p", "x_p"}
    assert required["controller"] == {"acc_sensor", "V_valve"}


@pytest.mark.parametrize("name", ["hammer", "seismic", "combined"])
def test_shipped_scenarios_declare_roles(name: str) -> None:
    s = Scenario.load(SCENARIOS / f"{name}.yaml")
    assert {c.role for c in s.model.components.values()} == {"plant", "controller", "levelling"}


def _error(path: Path, overrides: list[str]) -> str:
    with pytest.raises(BadInput) as info:
        prepare(Scenario.load(path, overrides))
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    return message


def test_wrong_causality_python_fmu() -> None:
    # PviPlant as the controller: its acc_sensor is an output, the controller role needs an input.
    msg = _error(SCENARIOS / "hammer.yaml", ["components.plant.role=controller"])
    assert re.search(r"components\.plant: role controller variable acc_sensor \(input, V\): FMU variable "
                     r"'acc_sensor' of PviPlant\.fmu has causality output, not input", msg), msg


@needs_cc
def test_missing_required_variable_without_map() -> None:
    # Without a map, the native plant has none of the role names.
    msg = _error(NATIVE, ["components.plant.map={}"])
    assert "components.plant: role plant variable V_valve (input, V): NativePviPlant.fmu has no variable " \
           "'V_valve'; add `map: {V_valve: <the FMU's name for it>}`" in msg, msg


@needs_cc
def test_missing_mapped_variable() -> None:
    msg = _error(NATIVE, ["components.controller.map.Hhat=H_estimate"])
    assert "components.controller: role controller variable Hhat (output, V): NativeTdc.fmu has no variable " \
           "'H_estimate'; fix map.Hhat" in msg, msg


@needs_cc
def test_wrong_causality_mapped() -> None:
    msg = _error(NATIVE, ["components.plant.map.a_p=u_valve_V"])
    assert "role plant variable a_p (output, m/s2): FMU variable 'u_valve_V' of NativePviPlant.fmu has causality " \
           "input, not output" in msg, msg


@needs_cc
def test_unit_mismatch() -> None:
    msg = _error(NATIVE, ["components.plant.map.a_p=vel_payload"])
    assert "role plant variable a_p (output, m/s2): FMU variable 'vel_payload' of NativePviPlant.fmu is in m/s, " \
           "not m/s2; map a_p to a variable in m/s2" in msg, msg


@needs_cc
def test_wrong_type() -> None:
    msg = _error(NATIVE, ["components.controller.map.u=enabled"])
    assert "role controller variable u (output, V): FMU variable 'enabled' of NativeTdc.fmu has causality " \
           "parameter" in msg, msg


@needs_cc
def test_unknown_map_key() -> None:
    msg = _error(NATIVE, ["components.plant.map.x_payload=z_payload"])
    assert "components.plant.map.x_payload: 'x_payload' is not a variable of the plant role" in msg, msg


def test_unknown_role() -> None:
    msg = _error(SCENARIOS / "hammer.yaml", ["components.plant.role=actuator"])
    assert "components.plant.role" in msg, msg


@needs_cc
def test_case_map_replaces_component_map() -> None:
    # A case that swaps the native plant for the Python one gives the Python names (here: no map).
    ok = Scenario.load(NATIVE, ["cases.passive.components.plant.map={}"])
    with pytest.raises(BadInput, match=r"cases\.passive\.components\.plant: role plant variable V_valve"):
        prepare(ok)


def test_optional_variable_absent_is_fine(tmp_path: Path) -> None:
    # PidController has no Hhat/u/Vc_prime: optional diagnostics of the controller role.
    # The shipped `pid` case swaps the controller for it under the same `role: controller`.
    s = Scenario.load(SCENARIOS / "hammer.yaml")
    assert s.model.components["controller"].role == "controller"
    assert s.system("pid").component("controller").fmu.name == "PidController.fmu"
    assert set(prepare(s, ["pid"])) == {"pid"}
