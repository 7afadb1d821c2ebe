"""What the bench's rows share: the scenarios, the two-FMU system, its loading, the loop's timing marks."""

from __future__ import annotations

import copy
import importlib
import time
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core import resources

SCENARIOS = resources.scenarios_dir()
HAMMER = SCENARIOS / "hammer.yaml"
NATIVE_SCENARIO = SCENARIOS / "hammer_native.yaml"


# -- the optional rows' providers (written by other parts of the project) -----------------------


def _optional(module: str, name: str) -> Any | None:
    """`module.name` if that module can be imported and has it, else None."""
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return None
    return getattr(mod, name, None)


# -- worker side: one measurement per process ---------------------------------------------------


class _Marks:
    """Progress callback that timestamps the loop every n/200 steps (wall and process CPU time).

    The per-step wall time is the median over those chunks, which a burst of load from another
    process on a shared machine does not move the way it moves a mean; CPU time is the mean.
    """

    def __init__(self) -> None:
        self.marks: list[tuple[int, float, float]] = []

    def __call__(self, k: int, n: int) -> None:
        if k > 0:
            self.marks.append((k, time.perf_counter(), time.process_time()))

    def per_step(self) -> tuple[float, float]:
        """(median wall seconds per step over the chunks, mean CPU seconds per step)."""
        if len(self.marks) < 2:
            raise RuntimeError("the run was too short to time its loop (fewer than two progress marks)")
        rates = [(t1 - t0) / (k1 - k0) for (k0, t0, _), (k1, t1, _) in zip(self.marks, self.marks[1:], strict=False)]
        (k0, _, c0), (k1, _, c1) = self.marks[0], self.marks[-1]
        return float(np.median(rates)), (c1 - c0) / (k1 - k0)


#: Plant parameters of the realistic rig (issue #17) that the bench leaves out, under the pythonfmu
#: plant's names and the native plant's (scenarios/hammer_native.yaml): every row runs without noise.
_RIG_KEYS = ("sensor_noise_psd", "sensor_hp_hz", "conditioning_gain", "adc_noise_rms", "noise_seed",
             "acc_noise_density", "f_hp_sensor", "gain_cond", "adc_noise_V")


def two_fmu_doc(doc: dict[str, Any]) -> dict[str, Any]:
    """The bench's system: the scenario's plant and controller only, on the idealised sensor (no levelling
    FMU, no noise), so that every row times the same two-FMU loop as the plain loop (d) and the native
    FMUs (e) compute, and the timings stay comparable with the earlier ones (docs/performance.md)."""
    doc = copy.deepcopy(doc)
    if "levelling" not in doc.get("components", {}):
        return doc
    del doc["components"]["levelling"]
    plant = doc["components"]["plant"].get("parameters") or {}
    doc["components"]["plant"]["parameters"] = {k: v for k, v in plant.items() if k not in _RIG_KEYS}
    doc["connections"] = [c for c in doc.get("connections", []) if "levelling." not in f"{c['from']} {c['to']}"]
    doc["experiment"]["order"] = [c for c in doc["experiment"].get("order", []) if c != "levelling"]
    doc["record"]["variables"] = [v for v in doc["record"]["variables"] if not v.startswith("levelling.")]
    for case in doc.get("cases", {}).values():
        case.get("components", {}).pop("levelling", None)
        if "record" in case:
            case["record"] = [v for v in case["record"] if not v.startswith("levelling.")]
    return doc


def _load(scenario: Path, stop: float, overrides: list[str], case: str = "tdc") -> tuple[Any, dict, dict[str, Any]]:
    """The scenario, its prepared case (`systems[case]`) and its signals as `pvi-cosim run` makes them (arrays or
    streams, `runner.case_signals`; `np.asarray` gives the samples)."""
    from pvi_cosim.scenario.prepare import case_signals, prepare
    from pvi_cosim.scenario.schema import Scenario, load_scenario_doc
    from pvi_cosim.signals import disturbances

    sc = Scenario.from_doc(two_fmu_doc(load_scenario_doc(scenario)), scenario, [f"experiment.stop={stop}", *overrides])
    systems = prepare(sc, [case])
    m = sc.model
    sources = disturbances.build_sources(m.disturbances, sc.where, sc.path.parent)
    return sc, systems, case_signals(sc, sources)
