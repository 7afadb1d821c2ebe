"""The bench's optional peer rows: other co-simulation masters, when installed (`pip install .[peers]`).

Ecos (ecospy; its C++ library needs libtbb12) runs the bench's two-FMU system with the same FMU files,
parameters and hammer force as our master. Its only fixed-step algorithm exchanges after each step
(Jacobi), so its plant acceleration is checked against our master's Jacobi run (row j, or jn for
the native FMUs) before its time counts. The force is set and a_p read through ecospy's per-variable
calls every step, as a user feeding a measured signal would; that is part of its time.

CoFmuPy is not benchmarked here: it was not installable on the measuring machine (docs/performance.md).
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path
from typing import Any

import numpy as np


def available(module: str) -> bool:
    """Whether `module` can be imported (ecospy also needs its C++ library's libtbb)."""
    if importlib.util.find_spec(module) is None:
        return False
    try:
        importlib.import_module(module)
    except (ImportError, OSError):
        return False
    return True


def peer_rows() -> list[tuple[str, str, str]]:
    """(row name, bench worker, the reference run its a_p must equal) for every installed peer."""
    rows = []
    if available("ecospy"):
        from importlib.metadata import version

        v = version("ecospy")
        rows += [(f"p) Ecos (ecospy {v}), pythonfmu, Jacobi", "peer-ecos", "j"),
                 (f"p) Ecos (ecospy {v}), native C FMUs, Jacobi", "peer-ecos-native", "jn")]
    return rows


def _typed(kind: str, value: Any) -> Any:
    return {"Real": float, "Integer": int, "Enumeration": int, "Boolean": bool}.get(kind, str)(value)


def run_peer(worker: str, scenario: Path, stop: float, save: str | None) -> dict[str, Any]:
    """One peer measurement in this process, as the bench's workers report it."""
    from pvi_cosim.app import bench_common as bench

    if worker not in ("peer-ecos", "peer-ecos-native"):
        raise RuntimeError(f"unknown peer {worker}")
    if worker == "peer-ecos-native":
        build_native = bench._optional("pvi_cosim.toolchain.native", "build_native")
        if build_native is None or not bench.NATIVE_SCENARIO.is_file():
            raise RuntimeError("native FMUs not available")
        build_native()
        scenario = bench.NATIVE_SCENARIO
    return _ecos(scenario, stop, save)


def _ecos(scenario: Path, stop: float, save: str | None) -> dict[str, Any]:
    from ecospy import EcosSimulation, EcosSimulationStructure

    from pvi_cosim.app import bench_common as bench
    from pvi_cosim.fmi.checks import fmu_info

    sc, systems, sigs = bench._load(scenario, stop, ["experiment.algorithm=jacobi"])
    m = sc.model
    system = systems["tdc"]
    h = m.experiment.step
    n = round((m.experiment.stop - m.experiment.start) / h)
    t_setup = time.perf_counter()
    ss = EcosSimulationStructure()
    params: dict[str, Any] = {}
    for comp in system.components:
        ss.add_model(comp.name, str(comp.fmu))
        info = fmu_info(comp.fmu)
        params.update({f"{comp.name}::{k}": _typed(info.variables[k].type, v) for k, v in comp.parameters.items()})
    ss.add_parameter_set("bench", params)
    for conn in system.connections:
        ss.make_real_connection(f"{conn.source.component}::{conn.source.variable}",
                                f"{conn.target.component}::{conn.target.variable}")
    feeds = [(f"{ref.component}::{ref.variable}", np.asarray(sigs[name], dtype=float).tolist())
             for name, refs in system.inputs.items() for ref in refs]
    plant_map = (sc.model.components["plant"].map or {}) if "plant" in sc.model.components else {}
    a_p = f"plant::{plant_map.get('a_p', 'a_p')}"
    sim = EcosSimulation(structure=ss, step_size=h)
    try:
        for ident, values in feeds:  # the signals at the start time, as our master gives them
            sim.set_real(ident, values[0])
        if not sim.init(m.experiment.start, "bench"):
            raise RuntimeError("Ecos: init failed")
        out = np.empty(n + 1)
        out[0] = sim.get_real(a_p)
        marks = bench._Marks()
        chunk = max(1, n // 200)
        setup = time.perf_counter() - t_setup
        t0 = time.perf_counter()
        set_real, get_real, step = sim.set_real, sim.get_real, sim.step
        for k in range(n):
            for ident, values in feeds:
                set_real(ident, values[k])
            step(1)
            out[k + 1] = get_real(a_p)
            if (k + 1) % chunk == 0:
                marks(k + 1, n)
        loop = time.perf_counter() - t0
        sim.terminate()
    finally:
        sim.free()
        ss.free()
    per_step, cpu = marks.per_step()
    if save is not None:
        np.save(save, out)
    return {"steps": n, "per_step_s": per_step, "cpu_per_step_s": cpu, "setup_s": setup, "total_s": setup + loop}
