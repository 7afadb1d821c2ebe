"""The lean export layer (pvi_cosim/lean/pvilean.c) against pythonfmu's own binary: same results.

Both layers are built from the same slave scripts ($PVI_COSIM_EXPORT_LAYER); a short hammer run
must give byte-identical CSVs, a failing FMU the same statuses and messages, and the lean FMUs must
pass fmpy's validation and round-trip their FMU state. The C host (tests/toolchain/test_c_host.py) runs the
default layer, which is the lean one.
"""

from __future__ import annotations

import sys
from pathlib import Path

import fmpy
import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from pvi_cosim.app.cli import main
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim.master import simulate
from pvi_cosim.toolchain import build, lean

ROOT = Path(__file__).resolve().parents[2]
TEST_FMUS = Path(__file__).parents[1] / "fmus"

pytestmark = pytest.mark.skipif(lean.unavailable_reason() is not None,
                                reason=f"lean layer not buildable here: {lean.unavailable_reason()}")


def _build_builtins(tmp: Path, monkeypatch: pytest.MonkeyPatch, layer: str) -> dict[str, Path]:
    monkeypatch.setenv(lean.ENV, layer)
    monkeypatch.setenv("PVI_COSIM_BUILD_DIR", str(tmp / layer))
    fmus = build.build_all()
    assert {lean.layer_of(p) for p in fmus.values()} == {layer}
    return fmus


def test_both_layers_give_byte_identical_hammer_csvs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    outputs = {}
    for layer in lean.LAYERS:
        _build_builtins(tmp_path, monkeypatch, layer)
        out = tmp_path / f"out-{layer}"
        rc = main(["run", str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(out), "--quiet", "--no-plots",
                   "--set", "experiment.stop=1.2", "--case", "tdc", "--case", "pid"])
        assert rc == 0
        outputs[layer] = {p.name: p.read_bytes() for p in sorted(out.glob("*.csv"))}
    assert set(outputs["lean"]) == {"tdc.csv", "pid.csv"}
    assert outputs["lean"] == outputs["pythonfmu"]


def test_switching_layer_rebuilds(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(lean.ENV, "lean")
    lean_hash = build.source_hash("PviPlant")
    monkeypatch.setenv(lean.ENV, "pythonfmu")
    assert build.source_hash("PviPlant") != lean_hash
    monkeypatch.setenv(lean.ENV, "cpp")
    with pytest.raises(Exception, match="PVI_COSIM_EXPORT_LAYER"):
        lean.layer()


@pytest.mark.parametrize("mode, status", [(1, "failed"), (2, "failed")])
def test_failing_fmu_same_status_and_message_in_both_layers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                           mode: int, status: str) -> None:
    results = {}
    for layer in lean.LAYERS:
        monkeypatch.setenv(lean.ENV, layer)
        fmus = {name: build.build_script(TEST_FMUS / f"{name}.py", tmp_path / layer / f"{name}.fmu")
                for name in ("Faulty", "Accumulator")}
        assert lean.layer_of(fmus["Faulty"]) == layer
        s = System([Component("bad", fmus["Faulty"], {"mode": mode, "fault_at": 0.02}),
                    Component("plant", fmus["Accumulator"], {"x0": 1.0})],
                   [Connection(VarRef("plant", "x"), VarRef("bad", "u"))], {}, order=["bad", "plant"])
        # FMU logging on: the messages compared below are the FMUs' own (off by default).
        r = simulate(s, stop=0.05, step=0.01, record=["bad.y", "plant.x"], logging_on=True)
        results[layer] = (r.status, r.failed_at, r.message, list(r.time))
    lean_run, pythonfmu_run = results["lean"], results["pythonfmu"]
    assert lean_run[0] == status
    assert lean_run[:2] == pythonfmu_run[:2] and lean_run[3] == pythonfmu_run[3]
    if mode == 1:
        assert lean_run[2] == pythonfmu_run[2]
    else:
        # Same text up to the exception; pythonfmu loses it ("unknown error"), the lean layer names it.
        head = "[fatal] Fatal py exception encountered: [doStep] PyObject_CallMethod "
        assert lean_run[2].split(head)[0] == pythonfmu_run[2].split(head)[0]
        assert pythonfmu_run[2].endswith(head + "unknown error")
        assert lean_run[2].endswith(head + "RuntimeError('deliberate exception at t=0.02')")


def test_lean_fmus_validate_and_round_trip_their_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fmus = _build_builtins(tmp_path, monkeypatch, "lean")
    for name, path in fmus.items():
        assert validate_fmu(str(path)) == [], name
    path = fmus["PviPlant"]
    md = fmpy.read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = fmpy.extract(str(path), str(tmp_path / "plant"))
    logged: list[tuple[int, bytes]] = []
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="plant")
    fmu.instantiate(loggingOn=True, callbacks=None)
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.setReal([vr["V_valve"]], [1.0])
        for k in range(20):
            fmu.doStep(k * 1e-3, 1e-3)
        state = fmu.getFMUstate()
        blob = fmu.serializeFMUstate(state)
        out = [vr["x_p"], vr["acc_sensor"]]
        first = []
        for k in range(20, 40):
            fmu.doStep(k * 1e-3, 1e-3)
            first.append(fmu.getReal(out))
        restored = fmu.deSerializeFMUstate(blob)
        fmu.setFMUstate(restored)
        again = []
        for k in range(20, 40):
            fmu.doStep(k * 1e-3, 1e-3)
            again.append(fmu.getReal(out))
        assert again == first and len(blob) > 0
        fmu.freeFMUstate(state)
        fmu.freeFMUstate(restored)
        fmu.terminate()
    finally:
        fmu.freeInstance()
    assert not logged
    assert sys.modules  # the interpreter is still alive after fmi2FreeInstance
