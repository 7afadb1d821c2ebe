"""`extends: other.yaml` and "did you mean" for unknown keys (pvi_cosim/scenario/extends.py, schema.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.core.errors import BadInput
from pvi_cosim.scenario.schema import Scenario, load_scenario_doc
from pvi_cosim.signals import disturbances
from pvi_cosim.toolchain.build import builtin_path

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

PARENT = """
name: parent
components:
  plant: {fmu: PviPlant, role: plant, parameters: {adc_bits: 16, noise_seed: 1}}
  controller: {fmu: TdcController, role: controller, parameters: {Mbar_p: 0.04, f_n: 3.5}}
connections:
  - {from: plant.acc_sensor, to: controller.acc_sensor}
  - {from: controller.V_valve, to: plant.V_valve}
disturbances:
  blow: {kind: hammer, amplitude: -200.0, width: 0.008, times: [1.0]}
inputs: {force: plant.F_d}
experiment: {start: 0.0, stop: 8.0, step: 0.001}
record: {interval: 0.002, variables: [plant.a_p, controller.Hhat]}
analysis: {transient: 10.0, tde: null}
cases:
  passive: {components: {controller: {parameters: {enabled: false}}}}
  tdc: {components: {controller: {parameters: {enabled: true}}}}
  pid: {components: {controller: {fmu: PidController, parameters: {kp: 1.0}}}}
"""


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_child_merges_onto_parent_mappings_and_replaces_the_rest(tmp_path):
    write(tmp_path / "parent.yaml", PARENT)
    child = write(tmp_path / "child.yaml", """
extends: parent.yaml
name: child
components:
  plant: {parameters: {noise_seed: 7}}        # merged: adc_bits stays
experiment: {stop: 2.0}                       # merged: start and step stay
record: {variables: [plant.x_p]}              # a list: replaced whole
analysis: {tde: {hhat: controller.Hhat}}      # a mapping onto null: the child's mapping
cases: !replace
  tdc: {components: {controller: {parameters: {enabled: true, f_n: 2.0}}}}
""")
    m = Scenario.load(child).model
    assert m.name == "child"
    assert m.components["plant"].parameters == {"adc_bits": 16, "noise_seed": 7}
    assert m.components["controller"].parameters == {"Mbar_p": 0.04, "f_n": 3.5}
    assert (m.experiment.start, m.experiment.stop, m.experiment.step) == (0.0, 2.0, 0.001)
    assert m.record.variables == ["plant.x_p"] and m.record.interval == 0.002
    assert m.analysis.transient == 10.0 and m.analysis.tde is not None
    assert list(m.cases) == ["tdc"]
    assert m.cases["tdc"].components["controller"].parameters == {"enabled": True, "f_n": 2.0}
    assert [c.to for c in m.connections] == ["controller.acc_sensor", "plant.V_valve"]


def test_without_replace_cases_merge_case_by_case(tmp_path):
    write(tmp_path / "parent.yaml", PARENT)
    child = write(tmp_path / "child.yaml", "extends: parent.yaml\ncases: {tdc: {description: mine}}\n")
    m = Scenario.load(child).model
    assert list(m.cases) == ["passive", "tdc", "pid"]
    assert m.cases["tdc"].description == "mine"
    assert m.cases["tdc"].components["controller"].parameters == {"enabled": True}


def test_a_null_in_the_child_is_a_value_not_a_deletion(tmp_path):
    write(tmp_path / "parent.yaml", PARENT.replace("tde: null", "tde: {hhat: controller.Hhat}"))
    child = write(tmp_path / "child.yaml", "extends: parent.yaml\nanalysis: {tde: null}\n")
    assert Scenario.load(child).model.analysis.tde is None


def test_relative_paths_are_resolved_against_the_file_that_names_them(tmp_path):
    base = tmp_path / "lib" / "rig"
    (base / "fmus").mkdir(parents=True)
    shutil.copy(builtin_path("PviPlant"), base / "fmus" / "MyPlant.fmu")
    t = np.arange(0, 2.0, 0.01)
    np.savetxt(base / "ground.csv", np.column_stack([t, 0.1 * np.sin(2 * np.pi * t)]), delimiter=",",
               header="t,a", comments="")
    write(base / "parent.yaml", PARENT.replace("fmu: PviPlant", "fmu: fmus/MyPlant.fmu").replace(
        "  blow: {kind: hammer, amplitude: -200.0, width: 0.008, times: [1.0]}",
        "  ground: {kind: csv, path: ground.csv, time_column: t, accel_column: a}"))
    child = write(tmp_path / "studies" / "mine" / "child.yaml", "extends: ../../lib/rig/parent.yaml\nname: c\n")
    s = Scenario.load(child)
    system = s.system("tdc")
    assert system.component("plant").fmu.resolve() == (base / "fmus" / "MyPlant.fmu").resolve()
    sources = disturbances.build_sources(s.model.disturbances, s.where, s.path.parent)
    assert Path(sources["ground"].path).resolve() == (base / "ground.csv").resolve()


def test_a_chain_of_extends_resolves_each_level(tmp_path):
    write(tmp_path / "a.yaml", PARENT)
    write(tmp_path / "sub" / "b.yaml", "extends: ../a.yaml\nexperiment: {stop: 3.0}\n")
    c = write(tmp_path / "c.yaml", "extends: sub/b.yaml\nexperiment: {step: 0.002}\n")
    e = Scenario.load(c).model.experiment
    assert (e.stop, e.step) == (3.0, 0.002)


@pytest.mark.parametrize("files, start, shown", [
    ({"a.yaml": "extends: a.yaml\n"}, "a.yaml", "a.yaml -> a.yaml"),
    ({"a.yaml": "extends: b.yaml\n", "b.yaml": "extends: a.yaml\n"}, "a.yaml", "a.yaml -> b.yaml -> a.yaml"),
])
def test_a_cycle_is_refused_with_one_line(tmp_path, capsys, files, start, shown):
    for name, text in files.items():
        write(tmp_path / name, text)
    with pytest.raises(BadInput) as info:
        load_scenario_doc(tmp_path / start)
    assert shown in str(info.value) and "\n" not in str(info.value)
    assert main(["run", str(tmp_path / start), "--quiet", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and shown in err and "Traceback" not in err


@pytest.mark.parametrize("text, pattern", [
    ("extends: missing.yaml\n", r"extends: scenario file .*missing.yaml not found"),
    ("extends: [a.yaml]\n", r"extends: expected the path of another scenario file"),
    ("extends: parent.yaml\nrecord: !replace [plant.a_p]\n", r"!replace tags a mapping"),
])
def test_bad_extends_is_one_line_under_its_key(tmp_path, text, pattern):
    write(tmp_path / "parent.yaml", PARENT)
    with pytest.raises(BadInput, match=pattern) as info:
        Scenario.load(write(tmp_path / "child.yaml", text))
    assert "\n" not in str(info.value)


def test_an_error_in_the_parent_names_both_files(tmp_path):
    write(tmp_path / "parent.yaml", "name: [unclosed\n")
    with pytest.raises(BadInput, match=r"child.yaml: extends: .*parent.yaml: invalid YAML"):
        Scenario.load(write(tmp_path / "child.yaml", "extends: parent.yaml\n"))


@pytest.mark.parametrize("override, suggestion", [
    ("experiment.stpo=3", "experiment.stpo: unknown key; did you mean stop?"),
    ("components.plant.paramters={}", "components.plant.paramters: unknown key; did you mean parameters?"),
    ("connections.0.form=plant.a_p", "connections.0.form: unknown key; did you mean from?"),
    ("analysis.tde.hhatt=controller.Hhat", "analysis.tde.hhatt: unknown key; did you mean hhat?"),
    ("cases.tdc.componets={}", "cases.tdc.componets: unknown key; did you mean components?"),
    ("saturation.V.limt=1", "saturation.V.limt: unknown key; did you mean limit?"),
    ("extend=x.yaml", "extend: unknown key; did you mean extends?"),
])
def test_unknown_keys_say_which_known_key_is_meant(override, suggestion):
    with pytest.raises(BadInput) as info:
        Scenario.load(SCENARIOS / "hammer.yaml", [override])
    assert suggestion in str(info.value)


def test_an_unknown_key_with_no_near_miss_points_to_the_docs():
    with pytest.raises(BadInput, match=r"zzzz: unknown key; check its spelling against docs/scenarios.md"):
        Scenario.load(SCENARIOS / "hammer.yaml", ["zzzz=1"])


@pytest.mark.parametrize("name, parent", [
    ("hammer_full", "hammer.yaml"), ("hammer_native_plant", "hammer.yaml"),
    ("hammer_native_controller", "hammer.yaml"), ("hammer_native", "hammer_native_plant.yaml"),
    ("hammer_native_full", "hammer_native_plant.yaml")])
def test_the_hammer_family_builds_on_hammer_yaml(name, parent):
    """They keep hammer.yaml's disturbance, experiment and levelling, and only passive and tdc."""
    doc = yaml.load((SCENARIOS / f"{name}.yaml").read_text(), Loader=_TagLoader)  # noqa: S506 - a SafeLoader
    assert doc["extends"] == parent
    hammer, s = Scenario.load(SCENARIOS / "hammer.yaml").model, Scenario.load(SCENARIOS / f"{name}.yaml").model
    assert s.disturbances == hammer.disturbances and s.experiment == hammer.experiment
    assert s.components["levelling"] == hammer.components["levelling"]
    assert list(s.cases) == ["passive", "tdc"]
    assert s.cases["passive"].components == hammer.cases["passive"].components
    assert s.cases["tdc"].components == hammer.cases["tdc"].components


class _TagLoader(yaml.SafeLoader):
    """Reads the `!replace` tag as a plain mapping (this test looks at the file's own keys only)."""


_TagLoader.add_constructor("!replace", lambda loader, node: loader.construct_mapping(node, deep=True))
