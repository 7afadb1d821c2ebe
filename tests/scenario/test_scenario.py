"""Scenario validation: every malformed input is one line naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pvi_cosim.core.errors import BadInput
from pvi_cosim.scenario.prepare import prepare
from pvi_cosim.scenario.schema import Scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def write(tmp_path: Path, doc: dict | str, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False))
    return p


@pytest.fixture
def hammer_doc() -> dict:
    return yaml.safe_load((SCENARIOS / "hammer.yaml").read_text())


@pytest.mark.parametrize("name", ["hammer", "seismic", "combined"])
def test_shipped_scenarios_validate(name):
    s = Scenario.load(SCENARIOS / f"{name}.yaml")
    assert s.name == name
    assert {"passive", "tdc"} <= set(s.cases)
    systems = prepare(s)
    assert set(systems) == set(s.cases)


def expect_error(path: Path, pattern: str, overrides: list[str] | None = None, check_fmus: bool = False):
    with pytest.raises(BadInput) as info:
        s = Scenario.load(path, overrides)
        if check_fmus:
            prepare(s)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path)), msg
    import re

    assert re.search(pattern, msg), msg
    return msg


def test_unknown_key(tmp_path, hammer_doc):
    hammer_doc["experiment"]["stopp"] = 3
    expect_error(write(tmp_path, hammer_doc), r"experiment\.stopp: unknown key")


def test_wrong_type(tmp_path, hammer_doc):
    hammer_doc["experiment"]["stop"] = "soon"
    expect_error(write(tmp_path, hammer_doc), r"experiment\.stop: .*number")


def test_missing_required(tmp_path, hammer_doc):
    del hammer_doc["experiment"]["stop"]
    expect_error(write(tmp_path, hammer_doc), r"experiment\.stop: required key is missing")


def test_step_must_divide(tmp_path, hammer_doc):
    hammer_doc["experiment"]["step"] = 0.003
    expect_error(write(tmp_path, hammer_doc), r"experiment: .*does not divide")


def test_missing_fmu_file(tmp_path, hammer_doc):
    hammer_doc["components"]["plant"]["fmu"] = "vendor/Plant.fmu"
    expect_error(write(tmp_path, hammer_doc), r"components\.plant\.fmu: FMU file .*Plant.fmu not found",
                 check_fmus=True)


def test_unknown_variable(tmp_path, hammer_doc):
    hammer_doc["connections"][0]["from"] = "plant.acc_sensr"
    expect_error(write(tmp_path, hammer_doc), r"connections\.0\.from: .*acc_sensr.*did you mean acc_sensor",
                 check_fmus=True)


def test_causality_mismatch(tmp_path, hammer_doc):
    hammer_doc["connections"][0]["from"] = "controller.acc_sensor"
    expect_error(write(tmp_path, hammer_doc), r"connections\.0\.from: controller\.acc_sensor is a input",
                 check_fmus=True)


def test_unit_mismatch(tmp_path, hammer_doc):
    hammer_doc["connections"][1]["to"] = "plant.F_d"
    hammer_doc["inputs"]["force"] = []
    expect_error(write(tmp_path, hammer_doc), r"connections\.1: unit mismatch: controller\.V_valve is in V",
                 check_fmus=True)


def test_unknown_parameter(tmp_path, hammer_doc):
    hammer_doc["components"]["controller"]["parameters"]["Mbar"] = 0.1
    expect_error(write(tmp_path, hammer_doc), r"components\.controller\.parameters\.Mbar: .*no variable",
                 check_fmus=True)


def test_case_names_unknown_component(tmp_path, hammer_doc):
    hammer_doc["cases"]["tdc"]["components"]["ctrl"] = {"parameters": {}}
    expect_error(write(tmp_path, hammer_doc), r"cases\.tdc\.components\.ctrl: no such component")


def test_bad_disturbance(tmp_path, hammer_doc):
    hammer_doc["disturbances"]["blow"]["widht"] = 0.01
    path = write(tmp_path, hammer_doc)
    with pytest.raises(BadInput, match=r"disturbances\.blow\.widht: unknown key for a hammer"):
        from pvi_cosim.signals.disturbances import build_sources

        s = Scenario.load(path)
        build_sources(s.model.disturbances, s.where, path.parent)


def test_duplicate_key(tmp_path):
    text = (SCENARIOS / "hammer.yaml").read_text().replace("name: hammer", "name: hammer\nname: again")
    expect_error(write(tmp_path, text), r"duplicate key 'name'")


def test_not_utf8(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_bytes(b"name: \xff\xfe\n")
    expect_error(p, "not UTF-8")


def test_not_a_mapping(tmp_path):
    expect_error(write(tmp_path, "- 1\n- 2\n"), "a scenario is a YAML mapping")


def test_overrides(hammer_doc):
    s = Scenario.load(SCENARIOS / "hammer.yaml",
                      ["experiment.stop=2", "components.controller.parameters.Mbar_p=0.1",
                       "connections.0.to=controller.acc_sensor"])
    assert s.model.experiment.stop == 2.0
    assert s.model.components["controller"].parameters["Mbar_p"] == 0.1
    with pytest.raises(BadInput, match=r"--set connections\.9\.to"):
        Scenario.load(SCENARIOS / "hammer.yaml", ["connections.9.to=x.y"])
    with pytest.raises(BadInput, match="expected key.path=value"):
        Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop"])


def test_case_replaces_fmu_without_inheriting_parameters(tmp_path, hammer_doc, test_fmus):
    hammer_doc["cases"]["other"] = {"components": {"controller": {"fmu": str(test_fmus["Gain"])}}}
    s = Scenario.load(write(tmp_path, hammer_doc))
    comp = s.system("other").component("controller")
    assert comp.fmu == test_fmus["Gain"] and comp.parameters == {}
