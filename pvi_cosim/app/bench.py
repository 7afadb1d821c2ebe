"""`pvi-cosim bench`: our master against its peers and against the floor, measured in one run.

Every row runs in a fresh subprocess (`python -m pvi_cosim.app.bench --worker ...`), so one row's
imports, caches and heap do not inflate the next one's time or memory; the parent reads the child's
peak RSS from `os.wait4`. A worker times the stepping loop only (between two marks inside the
loop, after the FMUs are extracted, instantiated and initialized, and after the first steps);
setup = total wall time - per-step time x steps.

Rows (hammer scenario, TDC case, L = 1 ms):
  a) our master with the pythonfmu FMUs, order [controller, plant] and [plant, controller];
  b) OSP libcosim (libcosimpy) with the same FMUs (Jacobi: its only fixed-step algorithm);
  c) fmpy.ssp.simulate_ssp on the exported SSP (if `pvi_cosim.io.ssp_export.export_ssp` exists);
  d) the same physics and control law in one plain Python loop, no FMI (the floor for a Python master);
  e) our master with native C FMUs (if `pvi_cosim.toolchain.native.build_native` and
   scenarios/hammer_native.yaml exist);
  f) (a) with the pythonfmu plant in a server process of ours (`isolation: process`);
  g) (e) with the native plant in a server process; h) (e) with the native controller's win64 DLL
   in our win64 server under wine (`isolation: wine`; skipped without wine or mingw-w64).
"""

from __future__ import annotations

import argparse
import copy
import importlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core import resources
from pvi_cosim.core.atomic import write_text
from pvi_cosim.core.errors import SimulationError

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


#: Plant parameters of the realistic rig (issue #17) that the bench leaves out.
_RIG_KEYS = ("sensor_noise_psd", "sensor_hp_hz", "conditioning_gain", "adc_noise_rms", "noise_seed")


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


def _run_master(scenario: Path, stop: float, overrides: list[str], engine: str,
                case: str = "tdc") -> tuple[dict, Any]:
    from pvi_cosim.engines import simulate_with

    t_start = time.perf_counter()
    sc, systems, sigs = _load(scenario, stop, overrides, case)
    m = sc.model
    marks = _Marks()
    t0 = time.perf_counter()
    result = simulate_with(engine, systems[case], start=m.experiment.start, stop=m.experiment.stop,
                           step=m.experiment.step, algorithm=m.experiment.algorithm, signals=sigs,
                           record=list(m.record.variables), output_interval=m.record.interval,
                           limits=dict(m.limits), progress=marks)
    total = time.perf_counter() - t0
    if not result.ok:
        raise RuntimeError(f"{engine} run failed: {result.message}")
    per_step, cpu = marks.per_step()
    steps = result.steps
    return {"steps": steps, "per_step_s": per_step, "cpu_per_step_s": cpu, "setup_s": total - per_step * steps,
            "total_s": total, "load_s": t0 - t_start, "rows_recorded": len(result.time)}, result


def _plain_loop(scenario: Path, stop: float) -> tuple[dict, dict[str, np.ndarray]]:
    """The hammer TDC case as one Python loop over the FMUs' own physics modules, no FMI."""
    sys.path[:0] = [str(resources.fmu_sources() / "pvi_plant"), str(resources.fmu_sources() / "tdc_controller")]
    from pvi_plant_model import DEFAULTS, PlantModel
    from tdc_law import TdcLaw, TdcParams

    sc, systems, sigs = _load(scenario, stop, [])
    m = sc.model
    system = systems["tdc"]
    t0 = time.perf_counter()
    # Parameters as the FMUs receive them: FMI Real -> float, Boolean -> bool, Integer -> int.
    plant_p = {k: type(DEFAULTS[k])(v) for k, v in system.component("plant").parameters.items()}
    law_defaults = TdcParams()
    law_p = {k: type(getattr(law_defaults, k))(v) for k, v in system.component("controller").parameters.items()}
    plant = PlantModel(plant_p)
    law = TdcLaw(TdcParams(**law_p))
    h = m.experiment.step
    n = round((m.experiment.stop - m.experiment.start) / h)
    stride = round(m.record.interval / h)
    law_attr = {"V_valve": "v_valve", "Hhat": "hhat", "u": "u", "Vc_prime": "vp", "v_est": "v", "a_est": "a",
                "jerk_est": "jerk"}
    getters = []
    for ref in m.record.variables:
        comp, _, var = ref.partition(".")
        getters.append((plant, var) if comp == "plant" else (law, law_attr[var]))
    names = [g[1] for g in getters]
    from operator import attrgetter

    plant_get = attrgetter(*[v for o, v in getters if o is plant])
    law_get = attrgetter(*[v for o, v in getters if o is law])
    n_plant = sum(1 for o, _ in getters if o is plant)
    if any(o is law for o, _ in getters[:n_plant]):
        raise RuntimeError("plain loop: record plant variables before controller variables")
    data = np.full((n // stride + 1, len(names)), np.nan)
    data[0] = (*plant_get(plant), *law_get(law))
    inputs = [np.asarray(sigs[name]).tolist()
              for name in ("force", "base_displacement", "base_velocity", "base_acceleration")]
    force, xb, vb, ab = inputs
    start = m.experiment.start
    sample, step = law.sample, plant.step
    setup = time.perf_counter() - t0
    marks = _Marks()
    chunk = max(1, n // 200)
    t1 = time.perf_counter()
    # Order [controller, plant]: sample at t_k, the plant holds the command over [t_k, t_k+1].
    row = 1
    for k in range(n):
        v = sample(plant.acc_sensor, h)
        step(start + k * h, h, (v, xb[k], vb[k], ab[k], force[k]))
        if (k + 1) % stride == 0:
            data[row] = (*plant_get(plant), *law_get(law))
            row += 1
        if (k + 1) % chunk == 0:  # the same timing marks the master's progress callback gives
            marks(k + 1, n)
    loop = time.perf_counter() - t1
    per_step, cpu = marks.per_step()
    cols = {ref: data[:, j] for j, ref in enumerate(m.record.variables)}
    return {"steps": n, "per_step_s": per_step, "cpu_per_step_s": cpu, "setup_s": setup,
            "total_s": setup + loop}, cols


def _ssp_run(scenario: Path, stop: float) -> dict:
    export_ssp = _optional("pvi_cosim.io.ssp_export", "export_ssp")
    if export_ssp is None:
        raise RuntimeError("SSP export not available")
    from fmpy.ssp.simulation import simulate_ssp

    from pvi_cosim.scenario.schema import Scenario

    sc, _systems, sigs = _load(scenario, stop, ["experiment.algorithm=jacobi"])
    m = sc.model
    h = m.experiment.step
    with tempfile.TemporaryDirectory(prefix="pvi-bench-ssp-") as tmp:
        ssp = Path(tmp) / "hammer.ssp"
        export_ssp(Scenario.load(scenario, [f"experiment.stop={stop}"]), "tdc", ssp)
        marks = _Marks()
        n = round((m.experiment.stop - m.experiment.start) / h)
        mark_every = max(1, n // 200)

        def feeder(values: np.ndarray, timed: bool):  # noqa: ANN202 - simulate_ssp's input protocol
            table = np.asarray(values).tolist()

            def f(t: float) -> float:
                k = min(len(table) - 1, round((t - m.experiment.start) / h))
                if timed and k % mark_every == 0 and k > 0:
                    marks(k, n)
                return table[k]

            return f

        inputs = {name: feeder(v, i == 0) for i, (name, v) in enumerate(sigs.items())}
        t0 = time.perf_counter()
        rows = simulate_ssp(str(ssp), start_time=m.experiment.start, stop_time=m.experiment.stop,
                            step_size=h, input=inputs)
        total = time.perf_counter() - t0
    steps = len(rows)
    timed = len(marks.marks) >= 2
    if timed:
        per_step, cpu = marks.per_step()
    else:  # the archive has no system input named after our signals: time the whole call
        per_step = cpu = total / steps
    return {"steps": steps, "per_step_s": per_step, "cpu_per_step_s": cpu, "setup_s": total - per_step * steps,
            "total_s": total, "timed_by_marks": timed}


def _native_run(stop: float, overrides: list[str] | None = None) -> tuple[dict, Any]:
    build_native = _optional("pvi_cosim.toolchain.native", "build_native")
    if build_native is None or not NATIVE_SCENARIO.is_file():
        raise RuntimeError("native FMUs not available")
    build_native()
    return _run_master(NATIVE_SCENARIO, stop, list(overrides or []), "ours")


def _round_trips(n: int = 5000) -> dict[str, Any]:
    """Wall time of one request and its reply to an FMU server (an empty batch: the channel alone),
    median of 5 repeats of n; for the linux64 server and, with wine, the win64 one."""
    from pvi_cosim.fmi.remote import OP_QUIT, Channel, sub
    from pvi_cosim.toolchain import server

    out: dict[str, Any] = {}
    for platform in ("linux64", "win64"):
        try:
            argv, env = server.command(platform)
        except Exception as exc:  # noqa: BLE001 - no wine or no cross compiler: say why
            out[platform] = str(exc)
            continue
        channel = Channel(argv, env, lambda *_: None)
        try:
            channel.call(b"", 120.0)
            reps = []
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(n):
                    channel.call(b"", None)
                reps.append((time.perf_counter() - t0) / n * 1e6)
            out[platform] = float(np.median(reps))
        finally:
            channel.close(sub(OP_QUIT), 10.0)
    return out


def _call_costs(n: int = 20000) -> list[dict[str, Any]]:
    """Cost of each FMI call of a step against the Python it runs inside the FMU.

    The FMUs run in this interpreter, so their slave objects can be found and their methods timed
    directly; the difference is the FMI layer (ctypes and the FMUs' export layer, pvi_cosim.toolchain.lean or
    pythonfmu's C++: GIL, argument lists, the method call, the log-queue check). Minimum of 5 repeats
    of n calls each, process CPU time.
    """
    import ctypes
    import gc

    from pvi_cosim.fmi.checks import fmu_info
    from pvi_cosim.fmi.fmu import FmuInstance
    from pvi_cosim.toolchain.build import builtin_path

    def best(fn: Any) -> float:
        times = []
        for _ in range(5):
            t0 = time.process_time()
            for _ in range(n):
                fn()
            times.append(time.process_time() - t0)
        return min(times) / n * 1e6

    out = []
    with FmuInstance(fmu_info(builtin_path("PviPlant")), "plant") as plant, \
            FmuInstance(fmu_info(builtin_path("TdcController")), "controller") as ctrl:
        plant.initialize(0.0, None, {})
        ctrl.initialize(0.0, None, {"enabled": True})
        slaves = {type(o).__name__: o for o in gc.get_objects() if type(o).__name__ in ("PviPlant", "TdcController")}
        ports = {
            ("plant", "set"): plant.port(["V_valve", "x_base", "v_base", "a_base", "F_d"]),
            ("plant", "get"): plant.port(["acc_sensor", "a_p", "v_p", "x_p", "P_chamber", "mdot"]),
            ("controller", "set"): ctrl.port(["acc_sensor"]),
            ("controller", "get"): ctrl.port(["V_valve", "Vc_prime", "Hhat", "u"]),
        }
        t, h, true = ctypes.c_double(0.0), ctypes.c_double(1e-3), ctypes.c_int(1)
        pairs = (("plant", plant, slaves.get("PviPlant")), ("controller", ctrl, slaves.get("TdcController")))
        for name, fmu, slave in pairs:
            if slave is None:
                continue
            sp, gp = ports[(name, "set")], ports[(name, "get")]
            svrs, gvrs = list(sp._vrs)[: sp.size], list(gp._vrs)[: gp.size]
            zeros = [0.0] * sp.size
            rows = (
                (f"fmi2SetReal ({sp.size})", lambda a=sp.call_args, f=fmu: f.fast.set_real(*a),
                 lambda s=slave, v=svrs, z=zeros: s.set_real(v, z)),
                ("fmi2DoStep", lambda f=fmu: f.fast.do_step(f.fast.c_obj, t, h, true),
                 lambda s=slave: s.do_step(0.0, 1e-3)),
                (f"fmi2GetReal ({gp.size})", lambda a=gp.call_args, f=fmu: f.fast.get_real(*a),
                 lambda s=slave, v=gvrs: s.get_real(v)),
            )
            for call, via_fmi, direct in rows:
                fmi_us, py_us = best(via_fmi), best(direct)
                out.append({"fmu": name, "call": call, "via_fmi_us": fmi_us, "python_inside_us": py_us,
                            "fmi_layer_us": fmi_us - py_us})
    return out


def _worker(args: argparse.Namespace) -> int:
    import resource

    out: dict[str, Any]
    scenario = Path(args.scenario)
    if args.worker == "ours":
        out, result = _run_master(scenario, args.stop, [f"experiment.order=[{args.order}]", *args.set], "ours",
                                  args.case)
        if args.save:
            np.save(args.save, result.columns["plant.a_p"])
    elif args.worker == "libcosim":
        out, result = _run_master(scenario, args.stop, ["experiment.algorithm=jacobi", *args.set], "libcosim")
    elif args.worker == "plain":
        out, cols = _plain_loop(scenario, args.stop)
        if args.save:
            np.save(args.save, cols["plant.a_p"])
    elif args.worker == "ssp":
        out = _ssp_run(scenario, args.stop)
    elif args.worker == "calls":
        out = {"calls": _call_costs()}
    elif args.worker == "native":
        out, result = _native_run(args.stop, args.set)
    elif args.worker == "roundtrip":
        out = {"round_trip_us": _round_trips()}
    else:
        raise SystemExit(f"unknown worker {args.worker}")
    out["self_maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print("BENCH-RESULT " + json.dumps(out))
    return 0


# -- parent side ---------------------------------------------------------------------------------


@dataclass
class Row:
    name: str
    us_per_step: float
    realtime_factor: float
    peak_rss_mb: float
    setup_s: float
    steps: int
    extra: dict[str, Any]

    def as_json(self) -> dict[str, Any]:
        return {"name": self.name, "us_per_step": self.us_per_step, "realtime_factor": self.realtime_factor,
                "peak_rss_mb": self.peak_rss_mb}


class Skipped(Exception):
    pass


def _spawn(worker: str, stop: float, *, scenario: Path = HAMMER, order: str = "controller,plant",
           save: Path | None = None, sets: list[str] | None = None,
           kernel: bool = True, case: str = "tdc") -> tuple[dict[str, Any], float]:
    """Run one worker in a fresh interpreter; its result and its peak RSS [MB] (from wait4).
    `kernel=False` runs our master's Python loop instead of its C kernel (PVI_COSIM_KERNEL=0)."""
    cmd = [sys.executable, "-m", "pvi_cosim.app.bench", "--worker", worker, "--stop", repr(stop),
           "--scenario", str(scenario), "--order", order, "--case", case]
    for s in sets or []:
        cmd += ["--set", s]
    if save is not None:
        cmd += ["--save", str(save)]
    env = dict(os.environ, PYTHONHASHSEED="0", PVI_COSIM_KERNEL="1" if kernel else "0")
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, env=env, cwd=str(resources.CHECKOUT))
        _pid, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        text, errors = out.read(), err.read()
    line = next((ln for ln in text.splitlines() if ln.startswith("BENCH-RESULT ")), None)
    if proc.returncode != 0 or line is None:
        last = (errors.strip().splitlines() or ["no output"])[-1]
        if "not available" in last:
            raise Skipped(last.split(": ", 1)[-1])
        raise SimulationError(f"bench worker {worker} failed (exit {proc.returncode}): {last}")
    return json.loads(line[len("BENCH-RESULT "):]), usage.ru_maxrss / 1024.0


def _row(name: str, data: dict[str, Any], rss: float, step: float = 1e-3) -> Row:
    us = data["per_step_s"] * 1e6
    return Row(name, us, step / data["per_step_s"], rss, data["setup_s"], data["steps"], data)


def _best(repeat: int, worker: str, stop: float, **kw: Any) -> tuple[dict[str, Any], float]:
    """The fastest of `repeat` fresh-process runs (the least disturbed by other load), with its RSS."""
    runs = [_spawn(worker, stop, **kw) for _ in range(repeat)]
    return min(runs, key=lambda r: r[0]["per_step_s"])


def _profile(stop: float) -> list[tuple[str, float, float]]:
    """Where a step of (a) goes: cProfile of one run, grouped; (group, share, profiled us per step).

    The master's loop runs in its C kernel, which cProfile cannot see into: the kernel's own work and
    the FMI calls it makes (ctypes, the FMUs' export layer) are the time of the Python function that
    calls the kernel (`pvi_cosim.cosim.kernel.run`), less the FMUs' Python, which runs in this interpreter
    and thread and is profiled as usual. The FMI layer alone is measured separately (`_call_costs`).
    Time in built-ins (sum, setattr, numpy) goes to the group of the function that called it.
    """
    import cProfile
    import pstats

    from pvi_cosim.engines import simulate_with

    sc, systems, sigs = _load(HAMMER, stop, [])
    m = sc.model
    kw = dict(start=m.experiment.start, stop=m.experiment.stop, step=m.experiment.step,
              algorithm=m.experiment.algorithm, signals=sigs, record=list(m.record.variables),
              output_interval=m.record.interval, limits=dict(m.limits))
    prof = cProfile.Profile()
    prof.enable()
    result = simulate_with("ours", systems["tdc"], **kw)
    prof.disable()
    stats = pstats.Stats(prof)
    groups: dict[str, float] = {}
    for (filename, _line, func), (_cc, _nc, tt, _ct, callers) in stats.stats.items():  # type: ignore[attr-defined]
        if filename == "~" and callers:
            for (c_file, _c_line, c_func), c_vals in callers.items():
                g = _group(c_file, c_func)
                groups[g] = groups.get(g, 0.0) + c_vals[2]
        else:
            g = _group(filename, func)
            groups[g] = groups.get(g, 0.0) + tt
    loop_groups = {g: v for g, v in groups.items() if g != _SETUP}
    total = sum(loop_groups.values())
    steps = max(1, result.steps)
    return [(g, v / total, v / steps * 1e6) for g, v in sorted(loop_groups.items(), key=lambda kv: -kv[1])]


_SETUP = "set-up (extract, instantiate, initialize)"


def _group(filename: str, func: str) -> str:
    name = Path(filename).name
    if func == "run" and Path(filename).parent.name == "kernel":
        return "master's C kernel + the FMI calls it makes (ctypes, the FMUs' export layer; not Python)"
    if name in ("pvi_plant_model.py", "tdc_law.py", "sample_clock.py"):
        return "FMU physics and control law (the FMUs' own Python, as in the plain loop)"
    if name in ("PviPlant.py", "TdcController.py", "sampled_controller.py", "fast_reals.py", "fmi2slave.py",
                "variables.py"):
        return "FMU wrappers: get/set by value reference, do_step checks (Python in the FMU)"
    # the Python loop (kernel off)
    if name in ("loop.py", "recorder.py", "guards.py") and func in ("run_loop", "record", "observe"):
        return "master: data exchange, recording, guards, loop (Python)"
    if name == "streams.py" and func == "chunk":
        return "master: signal chunks for the kernel (Python)"
    return _SETUP


def measure_rows(stop: float, *, repeat: int = 1, log: Any = print
                 ) -> tuple[list[Row], dict[str, float | None], dict[str, Any]]:
    """The comparison table: rows, ratios and notes (agreement of (a) and (d), skipped rows)."""
    rows: list[Row] = []
    notes: dict[str, Any] = {"skipped": {}}

    def add(name: str, worker: str, **kw: Any) -> None:
        data, rss = _best(repeat, worker, stop, **kw)
        rows.append(_row(name, data, rss))
        log(_fmt(rows[-1]))

    with tempfile.TemporaryDirectory(prefix="pvi-bench-") as tmp:
        a_path, d_path = Path(tmp) / "a.npy", Path(tmp) / "d.npy"
        add("a) ours, pythonfmu, [controller, plant]", "ours", save=a_path)
        add("a) ours, pythonfmu, [plant, controller]", "ours", order="plant,controller")
        add("a') ours, pythonfmu, [controller, plant], Python loop (kernel off)", "ours", kernel=False)
        add("b) libcosim (libcosimpy 0.0.6), Jacobi", "libcosim")
        try:
            add("c) fmpy.ssp.simulate_ssp, Jacobi", "ssp")
        except Skipped as exc:
            notes["skipped"]["c"] = str(exc)
            log("  c) fmpy.ssp.simulate_ssp: skipped: SSP export not available")
        add("d) plain Python loop, no FMI", "plain", save=d_path)
        a, d = np.load(a_path), np.load(d_path)
        if a.shape != d.shape:
            raise SimulationError(f"plain loop recorded {d.shape} samples of plant.a_p, the master {a.shape}")
        rel = float(np.max(np.abs(a - d)) / max(float(np.max(np.abs(a))), 1e-300))
        notes["a_vs_d_max_rel_diff_a_p"] = rel
        notes["a_max_abs_a_p"] = float(np.max(np.abs(a)))  # 0 before the blow: the agreement would be trivial
        log(f"     agreement (a) vs (d): max |a_p diff| / max |a_p| = {rel:.3g} over {a.size} samples")
        if not rel <= 1e-12:
            raise SimulationError(f"the plain loop does not compute what the master computes (rel. diff {rel:.3g})")
        try:
            add("e) ours, native C FMUs", "native")
            add("e') ours, native C FMUs, Python loop (kernel off)", "native", kernel=False)
        except Skipped as exc:
            notes["skipped"]["e"] = str(exc)
            log("  e) ours, native FMUs: skipped: native FMUs not available")
        _isolated_rows(add, notes, log)
    by = {r.name[:2]: r for r in rows}
    a_row = rows[0]
    ratios: dict[str, float | None] = {
        "ours_vs_libcosim": by["b)"].us_per_step / a_row.us_per_step,
        "ours_vs_plain_loop": by["d)"].us_per_step / a_row.us_per_step,
        "native_vs_ours": a_row.us_per_step / by["e)"].us_per_step if "e)" in by else None,
    }
    return rows, ratios, notes


def _isolated_rows(add: Any, notes: dict[str, Any], log: Any) -> None:
    """Rows f, g, h: a unit in a server process of ours (docs/fmu-hosts.md, Isolation)."""
    from pvi_cosim.toolchain import native, server

    add("f) ours, pythonfmu, the plant in a server process", "ours", sets=["components.plant.isolation=process"])
    try:
        add("g) ours, native C FMUs, the plant in a server process", "native",
            sets=["components.plant.isolation=process"])
    except Skipped as exc:
        notes["skipped"]["g"] = str(exc)
    if server.wine() is None or native.cross_compiler() is None or server.compiler("win64") is None:
        notes["skipped"]["h"] = "needs wine and x86_64-w64-mingw32-gcc"
        log("  h) wine row: skipped: needs wine and x86_64-w64-mingw32-gcc")
        return
    add("h) ours, native C FMUs, the controller's win64 DLL under wine", "native",
        sets=["components.controller.isolation=wine"])


def _fmt(r: Row) -> str:
    return (f"  {r.name:<44} {r.us_per_step * 1e-3:9.4f} {r.us_per_step:9.2f} {r.extra['cpu_per_step_s'] * 1e6:9.2f} "
            f"{r.realtime_factor:8.1f} {r.peak_rss_mb:8.1f} {r.setup_s:8.3f}")


HEADER = (f"  {'row':<44} {'wall s/s':>9} {'us/step':>9} {'cpu us':>9} {'x real':>8} {'RSS MB':>8} {'setup s':>8}")


def growth(lengths: list[float], *, log: Any = print) -> list[dict[str, Any]]:
    """Run time and peak memory of (a) against the simulated length, for two record settings.

    The hammer scenario's passive case: its TDC case leaves the isolator's stroke after about 50 s
    (a slow position drift, an unstable run by the scenario's limits), so it cannot run 100 s."""
    out = []
    for label, fixed in (("record every 1 ms (the scenario)", False), ("at most 1001 rows, any length", True)):
        for stop in lengths:
            stride = max(1, math.ceil(round(stop / 1e-3) / 1000))
            sets = [f"record.interval={stride * 1e-3!r}"] if fixed else []
            data, rss = _spawn("ours", stop, sets=sets, case="passive")
            entry = {"record": label, "stop_s": stop, "us_per_step": data["per_step_s"] * 1e6,
                     "total_s": data["total_s"], "peak_rss_mb": rss, "rows": data["rows_recorded"]}
            out.append(entry)
            log(f"  {label:<34} {stop:7g} s {entry['rows']:9d} rows {entry['us_per_step']:8.2f} us/step "
                f"{entry['total_s']:8.2f} s {rss:8.1f} MB")
    return out


def seismic_cost(*, log: Any = print) -> dict[str, Any]:
    """Wall time of the 260 s seismic scenario, every case, as `pvi-cosim run` does it (no plots)."""
    out_dir = Path(tempfile.mkdtemp(prefix="pvi-bench-seismic-"))
    cmd = [sys.executable, "-m", "pvi_cosim", "run", str(SCENARIOS / "seismic.yaml"), "--quiet", "--no-plots",
           "--out", str(out_dir)]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=str(resources.CHECKOUT))
    _pid, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    import shutil

    shutil.rmtree(out_dir, ignore_errors=True)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SimulationError(f"seismic run failed: {proc.stderr.read().decode() if proc.stderr else ''}")
    from pvi_cosim.scenario.schema import Scenario

    sc = Scenario.load(SCENARIOS / "seismic.yaml", [])
    length = sc.model.experiment.stop - sc.model.experiment.start
    res = {"wall_s": wall, "cases": list(sc.cases), "simulated_s": len(sc.cases) * length,
           "peak_rss_mb": usage.ru_maxrss / 1024.0}
    log(f"  seismic.yaml, {len(sc.cases)} cases ({', '.join(sc.cases)}), {len(sc.cases)} x {length:g} s simulated: "
        f"{wall:.1f} s wall (incl. CSV and metrics), {res['peak_rss_mb']:.0f} MB peak")
    return res


def formats_cost(length: float, run_s: float, run_what: str, *, n_signals: int = 15,
                 log: Any = print) -> dict[str, Any]:
    """Seconds and bytes to write one `length` s x 1 kHz x `n_signals` result in each format, against
    `run_s`, the time of the run that produced it; and the MF4 reader taking one channel back."""
    import shutil
    import tracemalloc

    from pvi_cosim.core.results import RunResult
    from pvi_cosim.io.atomic import write_csv
    from pvi_cosim.io.result_formats import Column, write_mat, write_mf4, write_parquet
    from pvi_cosim.signals.measurements import load_mf4

    n = round(length * 1000) + 1
    rng = np.random.default_rng(18)  # seeded: the same content (and compressibility) every time
    t = np.arange(n) * 1e-3
    cols = {f"plant.s{i}": np.cumsum(rng.standard_normal(n)) * 1e-6 for i in range(n_signals)}
    info = [Column(name, "m/s2", "benchmark signal", "plant", name[6:], "output") for name in cols]
    out_dir = Path(tempfile.mkdtemp(prefix="pvi-bench-formats-"))
    writers = {
        "csv": lambda p: write_csv(p, RunResult(t, cols)),
        "mat": lambda p: write_mat(p, t, cols, info),
        "mf4": lambda p: write_mf4(p, [("case", t, cols, info)]),
        "parquet": lambda p: write_parquet(p, t, cols, info, "case"),
    }
    res: dict[str, Any] = {"rows": n, "signals": n_signals, "run_s": run_s, "run": run_what, "formats": {}}
    log(f"  {n} rows x {n_signals} signals ({length:g} s at 1 kHz) against the run itself, {run_s:.1f} s ({run_what}):")
    try:
        for fmt, write in writers.items():
            path = out_dir / f"case.{fmt}"
            t0 = time.perf_counter()
            write(path)
            wall = time.perf_counter() - t0
            size = path.stat().st_size / 1e6
            res["formats"][fmt] = {"write_s": wall, "size_mb": size, "share_of_run": wall / run_s}
            log(f"    {fmt:<8} {wall:6.2f} s  {size:7.1f} MB  {100 * wall / run_s:5.1f} % of the run")
        tracemalloc.start()
        t0 = time.perf_counter()
        load_mf4(out_dir / "case.mf4", ["plant.s7"])
        wall, peak = time.perf_counter() - t0, tracemalloc.get_traced_memory()[1] / 1e6
        tracemalloc.stop()
        res["mf4_read_one_channel"] = {"read_s": wall, "peak_mb": peak}
        log(f"    MF4 reader, 1 of {n_signals} channels: {wall:.2f} s, {peak:.1f} MB peak (Python allocations)")
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)
    return res


def sweep_line(*, log: Any = print) -> dict[str, Any] | None:
    measure_speedup = _optional("pvi_cosim.app.sweep", "measure_speedup")
    if measure_speedup is None:
        log("  sweep speed-up: skipped: pvi_cosim.app.sweep.measure_speedup not available")
        return None
    res = dict(measure_speedup(n_runs=40, workers=2))
    log(f"  sweep of 40 runs on 2 workers: serial {res['serial_s']:.1f} s, parallel {res['parallel_s']:.1f} s, "
        f"speed-up {res['speedup']:.2f}x")
    return res


def run_bench(*, quick: bool = False, stop: float | None = None, json_path: Path | None = None,
              log: Any = print) -> dict[str, Any]:
    """The whole benchmark; returns (and optionally writes) the JSON document."""
    stop = stop if stop is not None else (2.0 if quick else 10.0)
    import platform

    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else ""
    repeat = 1 if quick else 3
    load0 = os.getloadavg()[0]
    log(f"pvi-cosim bench: hammer scenario, TDC case, L = 1 ms, {stop:g} s simulated; "
        f"{os.cpu_count()} CPUs ({cpu}), Python {platform.python_version()}; load average {load0:.2f}")
    from pvi_cosim.toolchain import lean

    log(f"  pythonfmu FMUs' linux64 export layer: {lean.layer()} (${lean.ENV}; docs/fmu-hosts.md)")
    log(f"  each row: fresh process, best of {repeat}; us/step = median over 200 chunks of the loop (wall); "
        "cpu us = process CPU time per step; setup = extract + instantiate + initialize")
    log(HEADER)
    rows, ratios, notes = measure_rows(stop, repeat=repeat, log=log)
    log("ratios (above 1: ours is faster):")
    for k, v in ratios.items():
        log(f"  {k:<20} {'n/a' if v is None else f'{v:.2f}'}")
    a = rows[0]
    by = {r.name[:2]: r for r in rows}
    log(f"targets: a >= 5x faster than b: {'met' if ratios['ours_vs_libcosim'] >= 5 else 'NOT met'}; "
        f"a <= 1.5x the cost of d: {'met' if 1 / ratios['ours_vs_plain_loop'] <= 1.5 else 'NOT met'}; "
        f"a >= 50x real time: {'met' if a.realtime_factor >= 50 else 'NOT met'}"
        + ("" if "e)" not in by else
           f"; e >= 500x real time: {'met' if by['e)'].realtime_factor >= 500 else 'NOT met'}"))
    for key, fast, slow in (("a", a, by.get("a'")), ("e", by.get("e)"), by.get("e'"))):
        if fast is not None and slow is not None:
            gain = slow.us_per_step / fast.us_per_step
            notes[f"kernel_vs_python_loop_{key}"] = gain
            log(f"  C kernel against the Python loop, row {key}: {gain:.2f}x faster")
    log("where a step of (a) goes: cProfile of one run, grouped (profiling inflates many small calls;")
    log(f"  'est. us' = share x the unprofiled {a.us_per_step:.2f} us/step of (a)):")
    prof = _profile(min(stop, 2.0))
    for g, share, _us in prof:
        log(f"  {share * 100:5.1f} %  est. {share * a.us_per_step:6.2f} us  {g}")
    log("each FMI call of a step, against the Python it runs inside the FMU (CPU us per call):")
    calls, _rss = _spawn("calls", 1.0)
    for c in calls["calls"]:
        log(f"  {c['fmu']:<10} {c['call']:<18} via FMI {c['via_fmi_us']:6.2f}   inside {c['python_inside_us']:6.2f}"
            f"   FMI layer {c['fmi_layer_us']:6.2f}")
    log(f"  FMI layer per step (6 calls): {sum(c['fmi_layer_us'] for c in calls['calls']):.2f} us")
    trips, _rss = _spawn("roundtrip", 1.0)
    for host, us in trips["round_trip_us"].items():
        log(f"  FMU server round trip ({host}, empty request and reply): "
            + (f"{us:.1f} us" if isinstance(us, float) else f"not measured: {us}"))
    for key, fast, slow in (("pythonfmu_plant", a, by.get("f)")), ("native_plant", by.get("e)"), by.get("g)")),
                            ("native_controller_wine", by.get("e)"), by.get("h)"))):
        if fast is not None and slow is not None:
            notes[f"isolation_cost_us_per_step_{key}"] = slow.us_per_step - fast.us_per_step
            log(f"  out of process, {key}: +{slow.us_per_step - fast.us_per_step:.1f} us per step")
    doc: dict[str, Any] = {"rows": [r.as_json() for r in rows], "ratios": ratios,
                           "details": [{"name": r.name, **r.extra, "peak_rss_mb": r.peak_rss_mb} for r in rows],
                           "notes": notes, "profile": [{"group": g, "share": s} for g, s, _ in prof],
                           "fmi_calls": calls["calls"], "server_round_trip_us": trips["round_trip_us"],
                           "simulated_s": stop, "cpus": os.cpu_count(), "cpu_model": cpu,
                           "load_average_start": load0, "export_layer": lean.layer()}
    if not quick:
        log("cost of the seismic scenario:")
        doc["seismic"] = seismic_cost(log=log)
    log("result formats (pvi-cosim run --format):")
    if "seismic" in doc:
        seis = doc["seismic"]
        run_s, what = seis["wall_s"] / len(seis["cases"]), "one seismic case: seismic.yaml's wall time / cases"
    else:
        run_s, what = a.us_per_step * 1e-6 * 26_000, "row a's time per step x 26000 steps"
    doc["formats"] = formats_cost(26.0 if quick else 260.0, run_s, what, log=log)
    log("growth with simulated length (our master, [controller, plant], hammer scenario, passive case):")
    doc["growth"] = growth([stop, 10 * stop] if quick else [10.0, 100.0, 1000.0], log=log)
    doc["sweep"] = sweep_line(log=log)
    doc["load_average_end"] = os.getloadavg()[0]
    log(f"load average at the end: {doc['load_average_end']:.2f} (other processes share these cores)")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        write_text(json_path, json.dumps(doc, indent=2, allow_nan=False) + "\n")
        log(f"wrote {json_path}")
    return doc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pvi_cosim.app.bench")
    p.add_argument("--worker", required=True)
    p.add_argument("--stop", type=float, required=True)
    p.add_argument("--scenario", default=str(HAMMER))
    p.add_argument("--order", default="controller,plant")
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--save")
    p.add_argument("--case", default="tdc")
    args = p.parse_args(argv)
    try:
        return _worker(args)
    except RuntimeError as exc:
        print(f"bench worker: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
