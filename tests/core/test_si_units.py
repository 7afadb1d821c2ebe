"""Units compared by SI base exponents, factor and offset (pvi_cosim.si_units)."""

from __future__ import annotations

from pathlib import Path

import pytest
from fmpy.model_description import read_model_description

from pvi_cosim.core import si_units
from pvi_cosim.core.units import UNITS

MD2 = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="U" guid="{u}">
  <CoSimulation modelIdentifier="U"/>
  <UnitDefinitions>
    <Unit name="Newton"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="milli"><BaseUnit m="1" factor="0.001"/></Unit>
    <Unit name="Celsius"><BaseUnit K="1" offset="273.15"/></Unit>
    <Unit name="bare"/>
  </UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="parameter" variability="fixed">
      <Real start="0" unit="Newton"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure/>
</fmiModelDescription>
"""


@pytest.mark.parametrize(("a", "b"), [("N", "kg.m/s2"), ("m/s2", "m/s^2"), ("m/s2", "m.s-2"),
                                      ("m/s2", "m.s^-2"), ("1/s", "Hz"), ("J/(kg.K)", "m2/(s2.K)"),
                                      ("V/(m/s2)", "V.s2/m"), ("kPa", "kN/m2"), ("m/s/s", "m/s2")])
def test_spellings_of_one_unit_agree(a: str, b: str) -> None:
    assert si_units.compare(a, b).kind == "same"


@pytest.mark.parametrize(("a", "b", "factor"), [("mm", "m", 1e-3), ("m", "mm", 1e3), ("kN", "N", 1e3),
                                                ("ms", "s", 1e-3), ("bar", "Pa", 1e5), ("g", "kg", 1e-3)])
def test_a_factor_is_reported_with_its_value(a: str, b: str, factor: float) -> None:
    match = si_units.compare(a, b)
    assert match.kind == "factor"
    assert match.factor == pytest.approx(factor, rel=1e-15)
    assert f"1 {a} = " in match.detail


def test_different_dimensions_and_offsets_and_unknowns() -> None:
    assert si_units.compare("m", "s").kind == "mismatch"
    assert "kg.m.s-2" in si_units.compare("N", "Pa").detail
    assert si_units.compare("degC", "K").kind == "offset"
    unknown = si_units.compare("furlong", "m")
    assert unknown.kind == "unknown" and "'furlong'" in unknown.detail
    # A side without a unit is not an error: vendor FMUs often declare none.
    assert si_units.compare(None, "m").ok and si_units.compare("m", "").ok


def test_project_table_parses_to_its_own_definitions() -> None:
    """Every unit our build writes into modelDescription.xml means what the parser reads from it
    (except `g`, which the project defines as standard gravity; the SI parser reads gram)."""
    for name, spec in UNITS.items():
        if name == "g":
            continue
        parsed = si_units.parse(name)
        assert parsed is not None, name
        expected = si_units.SiUnit(tuple(float(spec.get(b, 0)) for b in si_units.BASES), spec.get("factor", 1.0))
        assert parsed == expected, name


def test_definitions_from_an_fmi2_model_description(tmp_path: Path) -> None:
    xml = tmp_path / "modelDescription.xml"
    xml.write_text(MD2)
    defs = si_units.definitions(read_model_description(str(xml), validate=False).unitDefinitions)
    assert set(defs) == {"Newton", "milli", "Celsius"}  # `bare` has no BaseUnit: left to the parser
    assert si_units.compare("Newton", "kg.m/s2", defs).kind == "same"
    assert si_units.compare("milli", "m", defs).factor == pytest.approx(1e-3, rel=1e-15)
    assert si_units.compare("Celsius", "degC", defs).kind == "same"
    # A definition wins over the parser: an FMU may call standard gravity `g`.
    gravity = {"g": si_units.SiUnit(si_units.parse("m/s2").exponents, 9.80665)}  # type: ignore[union-attr]
    assert si_units.compare("g", "m/s2", gravity).factor == pytest.approx(9.80665, rel=1e-15)


@pytest.mark.parametrize("name", ["Feedthrough2", "Feedthrough3"])
def test_definitions_from_fmi2_and_fmi3_fmus(c_fmus: dict[str, Path], name: str) -> None:
    md = read_model_description(str(c_fmus[name]))
    defs = si_units.definitions(md.unitDefinitions)
    assert defs["N"] == defs["kg.m/s2"] == si_units.parse("N")
