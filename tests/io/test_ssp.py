"""SSP export/import and the closed-loop container FMU, cross-checked against fmpy's own masters."""

from __future__ import annotations

import copy
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import fmpy
import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd

from pvi_cosim.app.cli import main
from pvi_cosim.core.errors import BadInput
from pvi_cosim.cosim.master import simulate
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.io.container import export_container_fmu, zoh_input
from pvi_cosim.io.ssp_export import NS, export_ssp, fmpy_parameter_set, fmpy_ssp_inputs
from pvi_cosim.io.ssp_import import load_ssp
from pvi_cosim.scenario.prepare import prepare, signal_grid
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances

ROOT = Path(__file__).resolve().parents[2]
HAMMER = ROOT / "scenarios" / "hammer.yaml"
#: fmpy's SSP master does not reproduce our runs once the plant's sensor noise is on
#: (relative differences ~2e-4 in a_p from the second sample; with the noise off they agree exactly,
#: levelling FMU included): the comparisons with them run the realistic rig without its noise.
NOISE_OFF = ["components.plant.parameters.sensor_noise_psd=0", "components.plant.parameters.adc_noise_rms=0",
             "components.levelling.parameters.noise_rms=0"]
#: 2 s with the blow at 1 s: the TDC loop is saturating the valve and ringing down by the end.
SHORT_JACOBI = ["experiment.stop=2", "experiment.algorithm=jacobi", *NOISE_OFF]
COMPARED = ["plant.a_p", "plant.v_p", "plant.x_p", "plant.acc_sensor", "controller.V_valve"]


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def our_jacobi(scenario: Scenario, case: str, start_inputs: bool = True) -> tuple[dict[str, np.ndarray], object]:
    m = scenario.model
    system = prepare(scenario, [case])[case]
    t = signal_grid(scenario)
    sources = disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent)
    sigs = disturbances.evaluate(sources, t, scenario.where)
    r = simulate(system, start=m.experiment.start, stop=m.experiment.stop, step=m.experiment.step,
                 algorithm="jacobi", signals=sigs, record=COMPARED, start_inputs=start_inputs)
    assert r.ok, r.message
    return sigs, r


def assert_same(ours: np.ndarray, theirs: np.ndarray, name: str) -> None:
    scale = float(np.max(np.abs(ours)))
    assert scale > 0, f"{name} never moved: the comparison would prove nothing"
    np.testing.assert_allclose(theirs, ours, rtol=1e-9, atol=1e-9 * scale, err_msg=name)


@pytest.fixture(scope="module")
def hammer_ssp(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, Path]:
    scenario = Scenario.load(HAMMER, SHORT_JACOBI)
    return scenario, export_ssp(scenario, "tdc", tmp_path_factory.mktemp("ssp") / "hammer.ssp")


def test_annotations_sit_where_omsimulator_reads_them(hammer_ssp):
    """OMSimulator 3.0 (Model.cpp getSystemType, SystemWC importFromSSD_SimulationInformation) reads the
    *first* ssc:Annotation of ssd:System by its literal prefixed names and refuses any root-level element
    other than System, Units, Enumerations and DefaultExperiment."""
    _, path = hammer_ssp
    with zipfile.ZipFile(path) as zf:
        xml = zf.read("SystemStructure.ssd")
    root = ET.fromstring(xml)
    assert [el.tag.rpartition("}")[2] for el in root] == ["System", "Units", "DefaultExperiment"]
    first, second = root.find(_q("ssd", "System")).find(_q("ssd", "Annotations"))
    assert first.get("type") == "org.openmodelica" and second.get("type") == "org.pvi-cosim.scenario"
    info = first.find(f"{_q('oms', 'Annotations')}/{_q('oms', 'SimulationInformation')}")
    master = info.find(_q("oms", "FixedStepMaster"))
    assert master.get("description") == "oms-ma" and float(master.get("stepSize")) == 1e-3
    for literal in (b"<ssc:Annotation type=\"org.openmodelica\">", b"<oms:Annotations>",
                    b"<oms:SimulationInformation>", b"<oms:FixedStepMaster "):
        assert literal in xml


def test_exported_ssd_validates_and_describes_the_system(hammer_ssp):
    _, path = hammer_ssp
    ssd = read_ssd(str(path), validate=True)  # fmpy's SSP 1.0 schema
    assert {c.name: c.source for c in ssd.system.elements} == {
        "plant": "resources/PviPlant.fmu", "controller": "resources/TdcController.fmu",
        "levelling": "resources/LevellingController.fmu"}
    assert [(c.name, c.kind) for c in ssd.system.connectors] == [
        ("F_d", "input"), ("x_base", "input"), ("v_base", "input"), ("a_base", "input")]
    assert {u.name: (u.kg, u.m, u.s, u.A) for u in ssd.units}["V"] == (1, 2, -3, -1)
    with zipfile.ZipFile(path) as zf:
        assert {"resources/PviPlant.fmu", "resources/TdcController.fmu"} <= set(zf.namelist())
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    plant = root.find(f".//{_q('ssd', 'Component')}[@name='plant']")
    a_p = plant.find(f"{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}[@name='a_p']")
    assert a_p.get("kind") == "output" and a_p.find(_q("ssc", "Real")).get("unit") == "m/s2"
    de = root.find(_q("ssd", "DefaultExperiment"))
    assert (de.get("startTime"), de.get("stopTime")) == ("0.0", "2.0")
    params = {p.name: p.value for p in fmpy_parameter_set(path).parameters}
    controller = {k: v for k, v in params.items() if k.startswith("controller.")}
    assert controller == {"controller.Mbar_p": 0.04, "controller.zeta": 1.0, "controller.f_n": 3.50141,
                          "controller.a_leak": 0.1, "controller.enabled": True}
    assert params["plant.noise_seed"] == 1 and params["plant.conditioning_gain"] == 1.0
    assert params["levelling.kp"] == 1.24 and params["levelling.noise_seed"] == 1


def test_passive_case_binds_enabled_false_as_a_python_bool(tmp_path, passive_hammer):
    scenario = Scenario.load(HAMMER, SHORT_JACOBI)
    path = export_ssp(scenario, "passive", tmp_path / "p.ssp")
    params = {p.name: p.value for p in fmpy_parameter_set(path).parameters}
    # fmpy sets a Boolean as value != 0.0: the string "false" would switch the controller on.
    assert params["controller.enabled"] is False
    # The anchor of the SSP chain: fmpy's master on our export gives the exact passive response.
    sigs, _ = our_jacobi(scenario, "passive")
    exp = scenario.model.experiment
    res = simulate_ssp(str(path), start_time=exp.start, stop_time=exp.stop, step_size=exp.step,
                       parameter_set=fmpy_parameter_set(path), input=fmpy_ssp_inputs(sigs, exp.start, exp.step))
    n = round((exp.stop - exp.start) / exp.step)
    t_after = exp.start + (np.arange(n) + 1) * exp.step  # fmpy's row i: the values after step i
    passive_hammer(t_after, res["plant.x_p"][:n], res["plant.v_p"][:n])


def test_fmpy_simulate_ssp_equals_our_jacobi_master(hammer_ssp):
    scenario, path = hammer_ssp
    sigs, r = our_jacobi(scenario, "tdc")
    exp = scenario.model.experiment
    assert all(v[0] == 0.0 for v in sigs.values())  # fmpy's connectors start at 0.0
    res = simulate_ssp(str(path), start_time=exp.start, stop_time=exp.stop, step_size=exp.step,
                       parameter_set=fmpy_parameter_set(path), input=fmpy_ssp_inputs(sigs, exp.start, exp.step))
    n = len(r.time) - 1  # fmpy's row i holds the values after the step that starts at t_i
    assert len(res) >= n
    np.testing.assert_allclose(res["time"][:n], r.time[:n], rtol=0, atol=1e-9)  # fmpy sums the steps up
    for name in COMPARED:
        assert_same(r.columns[name][1:], res[name][:n], name)


@pytest.mark.parametrize("case", ["tdc", "pid", "passive"])  # pid: a replaced FMU with its own record list
def test_run_ssp_reproduces_the_scenario_run(tmp_path, case, passive_hammer):
    ssp = tmp_path / "h.ssp"
    assert main(["export-ssp", str(HAMMER), "--case", case, "--set", "experiment.stop=1.2", "-o", str(ssp)]) == 0
    assert main(["run", str(ssp), "--out", str(tmp_path / "a"), "--quiet", "--no-plots"]) == 0
    assert main(["run", str(HAMMER), "--case", case, "--set", "experiment.stop=1.2", "--out", str(tmp_path / "b"),
                 "--quiet", "--no-plots"]) == 0
    a, b = read_csv(tmp_path / "a" / f"{case}.csv"), read_csv(tmp_path / "b" / f"{case}.csv")
    assert list(a) == list(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert np.max(np.abs(a["plant.a_p"])) > 0.1  # the blow at 1 s is in the run
    if case == "passive":
        passive_hammer(a["time"], a["plant.x_p"], a["plant.v_p"])
    assert (tmp_path / "a" / "metrics.json").read_text() == (tmp_path / "b" / "metrics.json").read_text()


def _rewrite(src: Path, dst: Path, edit) -> Path:  # noqa: ANN001 - edit(root) changes the SSD in place
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                root = ET.fromstring(data)
                edit(root)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(item, data)
    return dst


def _drop_annotations(root: ET.Element) -> None:
    system = root.find(_q("ssd", "System"))
    system.remove(system.find(_q("ssd", "Annotations")))


def _foreign(root: ET.Element) -> None:
    """What another tool might write: no pvi-cosim annotation, parameters on each component."""
    _drop_annotations(root)
    system = root.find(_q("ssd", "System"))
    bindings = system.find(_q("ssd", "ParameterBindings"))
    system.remove(bindings)
    for name in ("plant", "controller", "levelling"):
        own = copy.deepcopy(bindings)
        for pset in own.iter(_q("ssv", "Parameters")):
            for p in list(pset):
                if p.get("name").startswith(f"{name}."):
                    p.set("name", p.get("name").removeprefix(f"{name}."))
                else:
                    pset.remove(p)
        component = system.find(f"{_q('ssd', 'Elements')}/{_q('ssd', 'Component')}[@name='{name}']")
        component.append(own)


def test_foreign_ssp_runs_with_disturbances_from_a_scenario_file(tmp_path):
    ssp = export_ssp(Scenario.load(HAMMER, ["experiment.stop=1.2"]), "tdc", tmp_path / "h.ssp")
    foreign = _rewrite(ssp, tmp_path / "foreign.ssp", _foreign)
    read_ssd(str(foreign), validate=True)
    with load_ssp(foreign) as s:
        assert s.cases == ["default"] and s.model.disturbances == {}
        assert s.model.experiment.step == 1e-3  # the FMUs' DefaultExperiment: SSP 1.0 has no step
        assert s.model.components["controller"].parameters["enabled"] is True
    args = ["--quiet", "--no-plots", "--set", "experiment.stop=1.2"]
    assert main(["run", str(foreign), "--scenario", str(HAMMER), "--out", str(tmp_path / "a"), *args]) == 0
    assert main(["run", str(HAMMER), "--case", "tdc", "--out", str(tmp_path / "b"), *args]) == 0
    a, b = read_csv(tmp_path / "a" / "default.csv"), read_csv(tmp_path / "b" / "tdc.csv")
    for k in b:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_parameter_file_in_the_archive_with_a_prefix(hammer_ssp, tmp_path):
    """A system-level binding to resources/controller.ssv with bare names and prefix="controller."."""
    with zipfile.ZipFile(hammer_ssp[1]) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    system = root.find(_q("ssd", "System"))
    binding = system.find(f"{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}")
    pset = binding.find(f"{_q('ssd', 'ParameterValues')}/{_q('ssv', 'ParameterSet')}")
    binding.remove(binding.find(_q("ssd", "ParameterValues")))
    binding.set("source", "resources/controller.ssv")
    binding.set("prefix", "controller.")
    for params in pset.iter(_q("ssv", "Parameters")):
        for p in [p for p in params if not p.get("name").startswith("controller.")]:
            params.remove(p)  # the file holds the controller's parameters only
    for p in pset.iter(_q("ssv", "Parameter")):
        p.set("name", p.get("name").removeprefix("controller."))
        if p.get("name") == "f_n":
            p.find(_q("ssv", "Real")).set("value", "17.5")
    moved = tmp_path / "ssv.ssp"
    with zipfile.ZipFile(hammer_ssp[1]) as zin, zipfile.ZipFile(moved, "w") as zout:
        for item in zin.infolist():
            if item.filename != "SystemStructure.ssd":
                zout.writestr(item, zin.read(item.filename))
        zout.writestr("SystemStructure.ssd", ET.tostring(root, encoding="UTF-8", xml_declaration=True))
        zout.writestr("resources/controller.ssv", ET.tostring(pset, encoding="UTF-8", xml_declaration=True))
    with load_ssp(moved) as s:
        params = s.model.components["controller"].parameters
    assert params == {"Mbar_p": 0.04, "zeta": 1.0, "f_n": 17.5, "a_leak": 0.1, "enabled": True}


def _insert(parent_path: str, xml: str):  # noqa: ANN202
    def edit(root: ET.Element) -> None:
        parent = root.find(parent_path) if parent_path else root
        parent.append(ET.fromstring(xml))
    return edit


def _set(path: str, attr: str, value: str):  # noqa: ANN202
    def edit(root: ET.Element) -> None:
        root.find(path).set(attr, value)
    return edit


SSD, SSC = NS["ssd"], NS["ssc"]
_SYS = _q("ssd", "System")
_ELEMENTS = f"{_SYS}/{_q('ssd', 'Elements')}"
_PLANT = f"{_ELEMENTS}/{_q('ssd', 'Component')}[@name='plant']"
_CONN = f"{_SYS}/{_q('ssd', 'Connections')}/{_q('ssd', 'Connection')}[@startElement='plant']"


@pytest.mark.parametrize("edit, message", [
    (_insert(_ELEMENTS, f'<ssd:System xmlns:ssd="{SSD}" name="inner"/>'), "Elements/System 'inner': nested systems"),
    (_insert(_ELEMENTS, f'<ssd:SignalDictionaryReference xmlns:ssd="{SSD}" name="bus" dictionary="d"/>'),
     "SignalDictionaryReference 'bus': signal dictionaries"),
    (_set(_PLANT, "type", "application/x-ssp-definition"), "Component 'plant': type 'application/x-ssp-definition'"),
    (_set(_PLANT, "source", "https://example.com/PviPlant.fmu"), "Component 'plant': source 'https://example.com"),
    (_set(_PLANT, "source", "resources/Missing.fmu"), "'resources/Missing.fmu' is not in the archive"),
    (_insert(f"{_SYS}/{_q('ssd', 'ParameterBindings')}/{_q('ssd', 'ParameterBinding')}",
             f'<ssd:ParameterMapping xmlns:ssd="{SSD}" source="resources/map.ssm"/>'),
     "ParameterBinding: ParameterMapping is not supported"),
    (_insert(_CONN, f'<ssc:LinearTransformation xmlns:ssc="{SSC}" factor="2"/>'),
     "Connection 4 (plant.acc_sensor -> controller.acc_sensor): LinearTransformation is not supported"),
    (_insert(f"{_SYS}/{_q('ssd', 'Connectors')}",
             f'<ssd:Connector xmlns:ssd="{SSD}" name="wind" kind="input">'
             f'<ssc:Real xmlns:ssc="{SSC}"/></ssd:Connector>'),
     "Connector 'wind': a system input must be one of the disturbance inputs F_d, x_base, v_base, a_base"),
    (_set(_CONN, "startConnector", "nope"), "startConnector 'nope' is not a connector of component 'plant'"),
    (_set(_q("ssd", "DefaultExperiment"), "stopTime", "soon"), "SystemStructure.ssd line"),
    (_set(f"{_PLANT}/{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}[@name='a_p']", "kind", "input"),
     "Connector 'a_p' is of kind input but the FMU variable is a output"),
    (_set(f"{_PLANT}/{_q('ssd', 'Connectors')}/{_q('ssd', 'Connector')}[@name='a_p']", "name", "a_payload"),
     "Component 'plant' (resources/PviPlant.fmu): Connector 'a_payload': the FMU has no variable"),
])
def test_unsupported_ssd_content_is_a_clear_bad_input(hammer_ssp, tmp_path, edit, message):
    bad = _rewrite(hammer_ssp[1], tmp_path / "bad.ssp", edit)
    with pytest.raises(BadInput) as exc:
        with load_ssp(bad):
            pass
    assert str(bad) in str(exc.value) and message in str(exc.value)


def test_missing_stop_time_names_the_fix(hammer_ssp, tmp_path):
    def edit(root: ET.Element) -> None:
        root.remove(root.find(_q("ssd", "DefaultExperiment")))
        _drop_annotations(root)

    bad = _rewrite(hammer_ssp[1], tmp_path / "nostop.ssp", edit)
    with pytest.raises(BadInput, match=r"experiment.stop: required key is missing.*--set experiment.stop="):
        with load_ssp(bad):
            pass
    with load_ssp(bad, ["experiment.stop=0.5"]) as s:
        assert s.model.experiment.stop == 0.5


def test_not_an_ssp(tmp_path):
    (tmp_path / "x.ssp").write_text("hello")
    with pytest.raises(BadInput, match="not an SSP archive"):
        with load_ssp(tmp_path / "x.ssp"):
            pass
    with zipfile.ZipFile(tmp_path / "y.ssp", "w") as zf:
        zf.writestr("other.xml", "<a/>")
    assert main(["run", str(tmp_path / "y.ssp")]) == 2


def test_passive_container_fmu_is_the_exact_passive_response(tmp_path, passive_hammer):
    scenario = Scenario.load(HAMMER, ["experiment.stop=1.5", "experiment.algorithm=jacobi"])
    fmu = export_container_fmu(scenario, "passive", tmp_path / "passive.fmu")
    sigs, _ = our_jacobi(scenario, "passive")
    exp = scenario.model.experiment
    res = fmpy.simulate_fmu(str(fmu), start_time=exp.start, stop_time=exp.stop, output_interval=exp.step,
                            input=zoh_input(signal_grid(scenario), sigs), output=["x_p", "v_p"])
    passive_hammer(res["time"], res["x_p"], res["v_p"])


@pytest.mark.parametrize("command", ["export-ssp", "export-fmu"])
@pytest.mark.parametrize(("setting", "expected"), [
    ("components.controller.step=0.002", "components.controller.step: {cmd} runs every FMU at experiment.step"),
    ("components.plant.interface=model-exchange", "components.plant.interface: {cmd} takes co-simulation FMUs"),
])
def test_exports_refuse_a_rate_or_an_interface_they_cannot_carry(tmp_path, capsys, command, setting, expected):
    # Before: the archive was written and every FMU ran at the base step as co-simulation in the importer.
    scenario = Path(__file__).resolve().parents[2] / "scenarios" / "hammer_native.yaml"
    out = tmp_path / ("s.ssp" if command == "export-ssp" else "c.fmu")
    assert main([command, str(scenario), "--case", "tdc", "--set", setting, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert expected.format(cmd=command) in err and err.count("\n") == 1, err
    assert not out.exists()
