"""Fixtures of the export tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pvi_cosim.scenario.schema import Scenario, load_scenario_doc

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.fixture(scope="session")
def native_loop(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    """hammer_native.yaml without its levelling loop (the one component with no native twin), 2 s: a
    closed loop of native FMUs only, for `export-fmu --native`."""
    doc = load_scenario_doc(SCENARIOS / "hammer_native.yaml")  # its `extends:` chain merged in
    del doc["components"]["levelling"]
    doc["connections"] = [c for c in doc["connections"] if "levelling" not in c["from"] + c["to"]]
    for case in doc["cases"].values():
        case["components"].pop("levelling", None)
    doc["experiment"].update(order=["controller", "plant"], stop=2.0)
    doc["record"]["variables"] = [v for v in doc["record"]["variables"] if not v.startswith("levelling")]
    path = tmp_path_factory.mktemp("native_loop") / "hammer_native_loop.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return Scenario.load(path)
