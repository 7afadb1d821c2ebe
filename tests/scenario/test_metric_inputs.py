"""Metric inputs resolved through `map:` (scenario/metric_inputs.py), and every error under the key the
user wrote: a swapped FMU never makes a figure of merit vanish with exit 0."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from pvi_cosim.app.runner import run_scenario
from pvi_cosim.core.errors import BadInput
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.scenario.prepare import prepare
from pvi_cosim.scenario.schema import Scenario, load_scenario_doc

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
PLANT_MAP = {"V_valve": "u_valve_V", "x_base": "z_base", "v_base": "dz_base", "a_base": "ddz_base",
             "F_d": "F_dist", "acc_sensor": "acc_meas_V", "a_p": "acc_payload", "v_p": "vel_payload",
             "x_p": "z_payload", "x_rel": "z_rel", "P_chamber": "p_chamber", "mdot": "mdot_in"}
SHORT = ["experiment.stop=1.6"]  # the blow at 1 s, the tdc response settled by 1.1 s


def hammer() -> dict:
    return yaml.safe_load((SCENARIOS / "hammer.yaml").read_text())


def native_plant(doc: dict, *, role: bool = True, mapped: bool = True) -> dict:
    """hammer.yaml with the plant swapped for NativePviPlant, wired under its own names, no analysis section."""
    doc = copy.deepcopy(doc)
    plant = {"fmu": "NativePviPlant", "parameters": {"acc_noise_density": 1.0e-14, "f_hp_sensor": 0.0159,
                                                     "gain_cond": 1.0, "adc_noise_V": 0.000534, "adc_bits": 16,
                                                     "noise_seed": 1}}
    if role:
        plant["role"] = "plant"
    if mapped:
        plant["map"] = dict(PLANT_MAP)
    doc["components"]["plant"] = plant
    doc["connections"] = [{"from": "plant.acc_meas_V", "to": "controller.acc_sensor"},
                          {"from": "controller.V_valve", "to": "plant.u_valve_V"},
                          {"from": "plant.z_rel", "to": "levelling.x_meas"},
                          {"from": "levelling.V_level", "to": "controller.V_level"}]
    doc["inputs"] = {"force": "plant.F_dist", "base_displacement": "plant.z_base",
                     "base_velocity": "plant.dz_base", "base_acceleration": "plant.ddz_base"}
    doc["record"]["variables"] = ["plant.acc_payload", "plant.z_payload", "controller.V_valve",
                                  "controller.Vc_prime", "controller.Hhat"]
    doc["limits"] = {"plant.z_payload": [-0.02, 0.02]}
    doc["cases"] = {k: doc["cases"][k] for k in ("passive", "tdc")}
    doc.pop("analysis", None)
    return doc


def scenario(tmp_path: Path, doc: dict, overrides: list[str] | None = None) -> Scenario:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return Scenario.load(path, overrides)


def test_a_mapped_plant_keeps_settling_time_and_tde_error(tmp_path):
    """Swapping PviPlant for NativePviPlant (other names, `map:`) with analysis left at its defaults
    gives the figures of merit of hammer.yaml's own run: the two plants agree to 1e-9 relative rms
    (docs/native.md; bit-identical on the machines measured), so the metrics agree far inside 1e-6."""
    swapped = run_scenario(scenario(tmp_path, native_plant(hammer()), SHORT), tmp_path / "n", cases=["tdc"],
                           progress=False, plots=False).cases[0].metrics
    own = run_scenario(Scenario.load(SCENARIOS / "hammer.yaml", SHORT), tmp_path / "h", cases=["tdc"],
                       progress=False, plots=False).cases[0].metrics
    for key in ("settling_time_2pct_s", "peak_response", "tde_error_ratio"):
        assert swapped.get(key) is not None, f"{key} vanished: {swapped}"
        assert swapped[key] == pytest.approx(own[key], rel=1e-6)


def test_the_resolved_inputs_name_the_fmus_own_variables(tmp_path):
    s = scenario(tmp_path, native_plant(hammer()))
    assert s.metric_inputs("tdc") == {
        "analysis.settling_signal": "plant.acc_payload", "analysis.tde.hhat": "controller.Hhat",
        "analysis.tde.vc_prime": "controller.Vc_prime", "analysis.tde.acceleration": "plant.acc_payload",
        "analysis.tde.mbar_p": "controller.Mbar_p"}
    a = s.analysis("tdc")
    assert (a.settling_signal, a.payload_acceleration, a.tde.acceleration) == ("plant.acc_payload",) * 3


def test_a_case_that_swaps_an_fmu_resolves_through_the_case_map(tmp_path):
    doc = hammer()
    doc["cases"]["tdc"]["components"]["plant"] = {"fmu": "PviPlant", "map": {"a_p": "a_p"}}
    doc["cases"]["pid"]["components"]["plant"] = {"map": {"F_d": "F_d"}}
    s = scenario(tmp_path, doc)
    maps = s.component_maps("tdc")
    assert maps["plant"] == {"a_p": "a_p"} and s.component_maps("passive")["plant"] == {}


def test_an_unmapped_default_is_refused_naming_the_key_to_set(tmp_path):
    """No role, no map: plant.a_p is no variable of NativePviPlant; today's code ran it with exit 0
    and no settling time."""
    doc = native_plant(hammer(), role=False, mapped=False)
    with pytest.raises(BadInput) as info:
        prepare(scenario(tmp_path, doc))
    msg = str(info.value)
    assert "analysis.settling_signal: plant.a_p: NativePviPlant.fmu has no variable 'a_p'" in msg
    assert "set analysis.settling_signal to the FMU's name for it, or map a_p to it in components.plant.map" in msg


def test_an_explicit_analysis_key_is_refused_under_its_own_key(tmp_path):
    doc = hammer()
    doc["analysis"] = {"settling_signal": "plant.a_pp"}
    with pytest.raises(BadInput, match=r"analysis.settling_signal: plant.a_pp: PviPlant.fmu has no variable "
                                       r"'a_pp' \(did you mean a_p"):
        prepare(scenario(tmp_path, doc), ["tdc"])


def test_a_swapped_controller_without_its_mbar_name_is_refused(tmp_path):
    """NativeTdc calls M̄' `M_bar_prime`, which no role maps: the off-line H would silently use 0.04."""
    doc = load_scenario_doc(SCENARIOS / "hammer_native_controller.yaml")
    doc.pop("analysis")
    with pytest.raises(BadInput) as info:
        prepare(scenario(tmp_path, doc), ["tdc"])
    assert "analysis.tde.mbar_p: controller.Mbar_p: NativeTdc.fmu has no variable 'Mbar_p' (did you mean " \
           "M_bar_prime?); set analysis.tde.mbar_p" in str(info.value)


def test_metric_inputs_are_recorded_without_being_listed(tmp_path):
    doc = hammer()
    doc["record"]["variables"] = ["plant.x_p"]
    s = scenario(tmp_path, doc, SHORT)
    assert s.record_variables("tdc") == ["plant.x_p", "controller.V_valve", "plant.a_p"]
    run = run_scenario(s, tmp_path / "o", cases=["tdc"], progress=False, plots=False)
    assert run.cases[0].metrics["settling_time_2pct_s"] is not None
    assert "plant.a_p" in read_csv(tmp_path / "o" / "tdc.csv")


def test_a_bad_saturation_variable_is_reported_under_saturation(tmp_path):
    doc = hammer()
    doc["saturation"] = {"controller.V_valv": {"limit": 10.0, "max_fraction": 0.2, "window": 1.0}}
    with pytest.raises(BadInput) as info:
        prepare(scenario(tmp_path, doc), ["tdc"])
    assert ": saturation.controller.V_valv: controller: TdcController.fmu has no variable 'V_valv'" in str(info.value)
    assert "record.variables" not in str(info.value)


def test_a_case_parameter_is_reported_under_the_cases_key(tmp_path):
    with pytest.raises(BadInput) as info:
        prepare(Scenario.load(SCENARIOS / "hammer.yaml", ["cases.tdc.components.controller.parameters.fn=3"]),
                ["tdc"])
    assert ": cases.tdc.components.controller.parameters.fn: " in str(info.value)
    assert "(did you mean f_n?)" in str(info.value)


def test_a_pid_case_has_no_tde_inputs_and_is_not_refused(tmp_path):
    s = Scenario.load(SCENARIOS / "hammer.yaml")
    assert not any(k.startswith("analysis.tde") for k in s.metric_inputs("pid"))
    prepare(s, ["pid"])


def test_a_bad_limits_variable_is_refused_before_any_case_runs(tmp_path):
    """Today's code found it only when the case started (after the cases before it had run), with
    neither the file nor the key in the message."""
    doc = hammer()
    doc["limits"]["plant.x_pp"] = doc["limits"].pop("plant.x_p")
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(BadInput) as info:
        prepare(Scenario.load(path), ["tdc"])
    assert str(info.value).startswith(f"{path}: limits.plant.x_pp: plant: PviPlant.fmu has no variable 'x_pp'")
