"""Self-contained SSP archives (`export-ssp --self-contained`): the disturbances ride along as our
native signal-source FMU, so OSP libcosim and fmpy's SSP master run the whole experiment and must
reproduce our Jacobi run; and the source FMU itself replays its table with the `table` rules."""

from __future__ import annotations

import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.validation import validate_fmu

from pvi_cosim.app.runner import run_scenario
from pvi_cosim.cosim.master import simulate
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.io.signal_source import write_signal_source
from pvi_cosim.io.ssp_export import NS, export_ssp, fmpy_parameter_set
from pvi_cosim.scenario.prepare import prepare, signal_grid
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.signals import disturbances
from pvi_cosim.toolchain import native

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the signal-source FMU")

ROOT = Path(__file__).resolve().parents[2]
HAMMER = ROOT / "scenarios" / "hammer.yaml"
#: fmpy's SSP master starts every connector at 0.0 and reads no output after initialization, so it
#: agrees with our run only where every signal and output is 0 at t_0: the rig without its sensor
#: noise (as tests/io/test_ssp.py runs it).
NOISE_OFF = ["components.plant.parameters.sensor_noise_psd=0", "components.plant.parameters.adc_noise_rms=0",
             "components.levelling.parameters.noise_rms=0"]
#: 2 s with the blow at 1 s; Jacobi, the algorithm both other masters use.
SHORT_JACOBI = ["experiment.stop=2", "experiment.algorithm=jacobi", *NOISE_OFF]
COMPARED = ["plant.a_p", "plant.x_p", "controller.V_valve"]


def our_jacobi(scenario: Scenario, case: str) -> dict[str, np.ndarray]:
    m = scenario.model
    system = prepare(scenario, [case])[case]
    sources = disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent)
    sigs = disturbances.evaluate(sources, signal_grid(scenario), scenario.where)
    r = simulate(system, start=m.experiment.start, stop=m.experiment.stop, step=m.experiment.step,
                 algorithm="jacobi", signals=sigs, record=COMPARED)
    assert r.ok, r.message
    return r.columns


def fmpy_run(ssp: Path) -> dict[str, np.ndarray]:
    """simulate_ssp's rows, shifted onto ours: its row i holds the values after the step from t_i (our
    row i+1). It sums its time step by step, so it takes one step past 2 s (2000 * 1e-3 < 2): dropped."""
    res = simulate_ssp(str(ssp), start_time=0.0, stop_time=2.0, step_size=1e-3, parameter_set=fmpy_parameter_set(ssp))
    return {name: res[name][:2000] for name in COMPARED}


def libcosim_run(ssp: Path, tmp: Path, steps: int = 2000) -> dict[str, np.ndarray]:
    """libcosim on the unpacked archive; samples of steps 1..N (the observer drops step 0)."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    with zipfile.ZipFile(ssp) as z:
        z.extractall(tmp)
    execution = CosimExecution.from_ssp_file(str(tmp), step_size=1_000_000)
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    observer = CosimObserver.create_time_series(buffer_size=steps + 100)
    execution.add_observer(observer)
    refs = {}
    for name in COMPARED:
        comp, var = name.split(".")
        vr = next(v.reference for v in execution.slave_variables(index[comp]) if v.name.decode() == var)
        refs[name] = (index[comp], vr)
        assert observer.start_time_series(index[comp], vr, CosimVariableType.REAL)
    assert execution.step(steps)
    out = {}
    for name, (idx, vr) in refs.items():
        _, got, values = observer.time_series_real_samples(idx, vr, 1, steps)
        assert list(got) == list(range(1, steps + 1))
        out[name] = np.asarray(values)
    return out


def assert_same(ours: np.ndarray, theirs: np.ndarray, name: str) -> None:
    scale = float(np.max(np.abs(ours)))
    assert scale > 0, f"{name} never moved: the comparison would prove nothing"
    # Measured: fmpy 0 (bit-identical), libcosim 1.1e-13 of the peak; 1e-9 is the bound.
    np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-9 * scale, err_msg=name)


@pytest.fixture(scope="module")
def archives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Scenario, Path]]:
    out = {}
    for label, mbar in (("paper", None), ("doubled", "0.08")):
        sets = SHORT_JACOBI + ([f"cases.tdc.components.controller.parameters.Mbar_p={mbar}"] if mbar else [])
        scenario = Scenario.load(HAMMER, sets)
        out[label] = scenario, export_ssp(scenario, "tdc", tmp_path_factory.mktemp(label) / "hammer.ssp",
                                          self_contained=True)
    return out


def test_archive_has_no_system_inputs(archives: dict[str, tuple[Scenario, Path]]) -> None:
    _, ssp = archives["paper"]
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
        with z.open("resources/signals.fmu") as fh:
            fmu = zipfile.ZipFile(fh)
            assert "resources/signals.csv" in fmu.namelist()
            head = fmu.read("resources/signals.csv").decode().splitlines()[0]
    system = root.find("ssd:System", NS)
    assert system.find("ssd:Connectors", NS) is None
    names = [c.get("name") for c in system.find("ssd:Elements", NS)]
    scenario, _ = archives["paper"]
    assert names == [*scenario.model.components, "signals"]
    assert head == "time,F_d,x_base,v_base,a_base"
    ends = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
            for c in system.find("ssd:Connections", NS)}
    assert ("signals", "F_d", "plant", "F_d") in ends


def test_source_fmu_validates(tmp_path: Path) -> None:
    fmu = write_signal_source(tmp_path / "s.fmu", np.array([0.0, 1.0]), {"force": np.array([0.0, 1.0])})
    assert validate_fmu(str(fmu)) == []


@pytest.mark.parametrize("tool", ["fmpy", "libcosim"])
def test_other_tools_reproduce_our_jacobi_run(archives: dict[str, tuple[Scenario, Path]], tool: str,
                                              tmp_path: Path) -> None:
    results = {}
    for label, (scenario, ssp) in archives.items():
        ours = our_jacobi(scenario, "tdc")
        theirs = fmpy_run(ssp) if tool == "fmpy" else libcosim_run(ssp, tmp_path / label)
        for name in COMPARED:
            assert_same(ours[name][1:], theirs[name], f"{tool} {label} {name}")
        results[label] = theirs["plant.a_p"]
    # The Mbar_p binding reached the controller in that tool: doubling it moves the payload signal by
    # 0.46 % of its peak (measured), six orders above the 1e-9 that each run matched ours with.
    change = np.max(np.abs(results["doubled"] - results["paper"])) / np.max(np.abs(results["paper"]))
    assert change > 1e-3, change


def test_libcosim_reproduces_a_run_on_base_motion(tmp_path: Path) -> None:
    """Seismic, where the base starts at -2.2 um: libcosim hands the source's initial output to the
    plant during initialization, as our master applies the inputs at t_0 before
    exitInitializationMode, so the two agree from the first step (measured 4.2e-13 of the peak)."""
    scenario = Scenario.load(ROOT / "scenarios" / "seismic.yaml", ["experiment.stop=2", "experiment.algorithm=jacobi"])
    ssp = export_ssp(scenario, "tdc", tmp_path / "seismic.ssp", self_contained=True)
    ours, theirs = our_jacobi(scenario, "tdc"), libcosim_run(ssp, tmp_path / "x")
    for name in COMPARED:
        assert_same(ours[name][1:], theirs[name], f"libcosim seismic {name}")


def test_our_run_of_the_archive_equals_the_scenario_run(tmp_path: Path) -> None:
    """`pvi-cosim run` of a self-contained archive of the seismic scenario (its sampled loop) sets
    the source component aside and takes the annotation's disturbances: the scenario's own CSV to the
    last digit, signal columns included."""
    scenario = Scenario.load(ROOT / "scenarios" / "seismic.yaml", ["experiment.stop=1"])
    ssp = export_ssp(scenario, "tdc", tmp_path / "seismic.ssp", self_contained=True)
    from pvi_cosim.io.ssp_import import load_ssp

    run_scenario(scenario, tmp_path / "direct", cases=["tdc"], progress=False, plots=False)
    with load_ssp(ssp) as packed:
        run_scenario(packed, tmp_path / "packed", progress=False, plots=False)
    a, b = read_csv(tmp_path / "direct" / "tdc.csv"), read_csv(tmp_path / "packed" / "tdc.csv")
    assert list(a) == list(b) and np.max(np.abs(a["base_acceleration"])) > 0
    for name in a:
        np.testing.assert_array_equal(b[name], a[name], err_msg=name)


def test_source_replays_with_the_table_rules(tmp_path: Path) -> None:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    t = np.array([0.0, 1.0, 1.0, 2.0])  # a repeated stamp at 1.0: a step from 2 to 5
    fmu = write_signal_source(tmp_path / "s.fmu", t, {"force": np.array([0.0, 2.0, 5.0, 7.0])})
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path / "x")),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s")
    slave.instantiate()
    slave.setupExperiment(startTime=-0.5)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    got = [slave.getReal([vr["F_d"]])[0]]  # before the first row: the first value holds
    now = -0.5
    for h in (1.0, 0.5, 1e-13 + 0.5 - 1e-13, 0.5, 1.0):
        slave.doStep(now, h)
        now += h
        got.append(slave.getReal([vr["F_d"], vr["a_base"]])[0])
    slave.terminate()
    slave.freeInstance()
    # t = 0.5 (linear: 1.0), 1.0 (right value of the jump: 5), 1.5 (6), 2.0 (7), 3.0 (last value holds)
    assert got == [0.0, 1.0, 5.0, 6.0, 7.0, 7.0]
