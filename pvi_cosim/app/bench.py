"""`pvi-cosim bench`: our master against its peers and against the floor, measured in one run.

Every row runs in a fresh subprocess (`python -m pvi_cosim.app.bench --worker ...`), so one row's
imports, caches and heap do not inflate the next one's time or memory; the parent reads the child's
peak RSS from `os.wait4`. A worker times the stepping loop only (between two marks inside the
loop, after the FMUs are extracted, instantiated and initialized, and after the first steps);
setup = total wall time - per-step time x steps.

Rows (hammer scenario, TDC case, L = 1 ms; the two-FMU system of `two_fmu_doc`, no sensor noise):
  a) our master with the pythonfmu FMUs, order [controller, plant] and [plant, controller] (sampled);
  j) the same, Jacobi: the reference of the Jacobi rows;
  b) OSP libcosim (libcosimpy) with the same FMUs (Jacobi: its only fixed-step algorithm);
  c) fmpy.ssp.simulate_ssp on the exported SSP of the same system, with its parameter set (Jacobi);
  d) the same physics and control law in one plain Python loop, no FMI (the floor for a Python master);
  e) our master with the native C FMUs, jn) the same, Jacobi (when a peer needs it);
  t) and t3) rows a) and e) through the typed path (a `scale: 1.0` connection; the native FMUs'
   FMI 3.0 twins), against the Real-only kernel of rows a) and e).
  f) the native plant of hammer_native_full.yaml with the TDC FMU, co-simulation, and (f') the same
   plant FMU through its Model Exchange interface under CVode (scenarios/hammer_native_me.yaml).
  p) peers when installed (`pvi_cosim.app.bench_peers`: Ecos).
Each row's plant acceleration is checked against ours in the same coupling before its time counts
(`agreement`), and the output states each row's coupling (`COUPLING`).
  x) (a) with the pythonfmu plant in a server process of ours (`isolation: process`);
  y) (e) with the native plant in a server process; z) (e) with the native controller's win64 DLL
   in our win64 server under wine (`isolation: wine`; skipped without wine or mingw-w64).
"""

from __future__ import annotations

import argparse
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

from pvi_cosim.app.bench_common import HAMMER, NATIVE_SCENARIO, SCENARIOS, _load, _Marks, _optional, two_fmu_doc
from pvi_cosim.core import resources
from pvi_cosim.core.atomic import write_text
from pvi_cosim.core.errors import SimulationError

__all__ = ["HAMMER", "NATIVE_SCENARIO", "SCENARIOS", "measure_rows", "run_bench", "two_fmu_doc"]
NATIVE_FULL = SCENARIOS / "hammer_native_full.yaml"
NATIVE_ME = SCENARIOS / "hammer_native_me.yaml"


def _options(m: Any, sigs: dict[str, Any], **kw: Any) -> Any:
    """The scenario model's run options (as `pvi-cosim run` makes them) with `kw` on top."""
    from pvi_cosim.cosim.options import RunOptions

    return RunOptions(stop=m.experiment.stop, start=m.experiment.start, step=m.experiment.step,
                      algorithm=m.experiment.algorithm, signals=sigs, record=list(m.record.variables),
                      output_interval=m.record.interval, limits=dict(m.limits), **kw)


def _run_master(scenario: Path, stop: float, overrides: list[str], engine: str,
                case: str = "tdc") -> tuple[dict, Any]:
    from pvi_cosim.engines import simulate_with

    t_start = time.perf_counter()
    sc, systems, sigs = _load(scenario, stop, overrides, case)
    m = sc.model
    marks = _Marks()
    t0 = time.perf_counter()
    result = simulate_with(engine, systems[case], _options(m, sigs, progress=marks))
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


def _ssp_run(scenario: Path, stop: float, save: str | None = None) -> dict:
    export_ssp = _optional("pvi_cosim.io.ssp_export", "export_ssp")
    if export_ssp is None:
        raise RuntimeError("SSP export not available")
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssd


    sc, _systems, sigs = _load(scenario, stop, ["experiment.algorithm=jacobi"])
    m = sc.model
    h = m.experiment.step
    with tempfile.TemporaryDirectory(prefix="pvi-bench-ssp-") as tmp:
        ssp = Path(tmp) / "hammer.ssp"
        # The bench's two-FMU system (as row a), and its parameters: simulate_ssp applies only the
        # ParameterSet it is given, not the archive's bindings; without them the controller would
        # run its FMU's defaults.
        export_ssp(sc, "tdc", ssp)
        bindings = read_ssd(str(ssp)).system.parameterBindings
        pset = bindings[0].parameterValues[0] if bindings and bindings[0].parameterValues else None
        if pset is None:
            raise RuntimeError("the exported SSP has no parameter binding for simulate_ssp")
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

        # The archive's system inputs are named after the variables the signals drive (F_d, ...).
        ssd = read_ssd(str(ssp))
        names = {c.name for c in ssd.system.connectors if c.kind == "input"}
        system = _systems["tdc"]
        routed = {(ref.variable if ref.variable in names else name): sigs[name]
                  for name, refs in system.inputs.items() for ref in refs if name in sigs}
        inputs = {name: feeder(v, i == 0) for i, (name, v) in enumerate(routed.items()) if name in names}
        t0 = time.perf_counter()
        rows = simulate_ssp(str(ssp), start_time=m.experiment.start, stop_time=m.experiment.stop,
                            step_size=h, parameter_set=pset, input=inputs)
        total = time.perf_counter() - t0
    a_p = next((n for n in (rows.dtype.names or ()) if n.endswith("plant.a_p")), None)
    if save is not None and a_p is not None:
        # simulate_ssp records each step's values after the step: row k holds t_(k+1)
        np.save(save, np.asarray(rows[a_p], dtype=float))
    steps = len(rows)
    timed = len(marks.marks) >= 2
    if timed:
        per_step, cpu = marks.per_step()
    else:  # the archive has no system input named after our signals: time the whole call
        per_step = cpu = total / steps
    return {"steps": steps, "per_step_s": per_step, "cpu_per_step_s": cpu, "setup_s": total - per_step * steps,
            "total_s": total, "timed_by_marks": timed}


def _native_run(stop: float, sets: list[str] | None = None) -> tuple[dict, Any]:
    build_native = _optional("pvi_cosim.toolchain.native", "build_native")
    if build_native is None or not NATIVE_SCENARIO.is_file():
        raise RuntimeError("native FMUs not available")
    build_native()
    return _run_master(NATIVE_SCENARIO, stop, list(sets or []), "ours")


def _native3_run(stop: float) -> tuple[dict, Any]:
    """Row (e) with the native FMUs' FMI 3.0 twins: the same physics through the typed path."""
    build_native = _optional("pvi_cosim.toolchain.native", "build_native")
    if build_native is None or not NATIVE_SCENARIO.is_file():
        raise RuntimeError("native FMUs not available")
    built = build_native(fmi=3)
    return _run_master(NATIVE_SCENARIO, stop, [f"components.plant.fmu={built['NativePviPlant']}",
                                               f"components.controller.fmu={built['NativeTdc']}"], "ours")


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
        if args.save:
            np.save(args.save, result.columns["plant.a_p"])
    elif args.worker == "plain":
        out, cols = _plain_loop(scenario, args.stop)
        if args.save:
            np.save(args.save, cols["plant.a_p"])
    elif args.worker.startswith("peer-"):
        from pvi_cosim.app.bench_peers import run_peer

        out = run_peer(args.worker, scenario, args.stop, args.save)
    elif args.worker == "ssp":
        out = _ssp_run(scenario, args.stop, args.save)
    elif args.worker == "calls":
        out = {"calls": _call_costs()}
    elif args.worker == "native":
        out, result = _native_run(args.stop, args.set)
        if args.save:
            np.save(args.save, next(v for k, v in result.columns.items() if k in ("plant.a_p", "plant.acc_payload")))
    elif args.worker == "native3":
        out, result = _native3_run(args.stop)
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
    calls the kernel (`pvi_cosim.cosim.kernel.KernelLoop.advance`), less the FMUs' Python, which runs in this
    interpreter and thread and is profiled as usual. The FMI layer alone is measured separately (`_call_costs`).
    Time in built-ins (sum, setattr, numpy) goes to the group of the function that called it.
    """
    import cProfile
    import pstats

    from pvi_cosim.engines import simulate_with

    sc, systems, sigs = _load(HAMMER, stop, [])
    m = sc.model
    options = _options(m, sigs)
    prof = cProfile.Profile()
    prof.enable()
    result = simulate_with("ours", systems["tdc"], options)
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
    if func == "advance" and Path(filename).parent.name == "kernel":
        return "master's C kernel + the FMI calls it makes (ctypes, the FMUs' export layer; not Python)"
    if name in ("pvi_plant_model.py", "tdc_law.py", "sample_clock.py"):
        return "FMU physics and control law (the FMUs' own Python, as in the plain loop)"
    if name in ("PviPlant.py", "TdcController.py", "sampled_controller.py", "fast_reals.py", "fmi2slave.py",
                "variables.py"):
        return "FMU wrappers: get/set by value reference, do_step checks (Python in the FMU)"
    # the Python loop (kernel off)
    if name in ("loop.py", "recorder.py", "guards.py") and func in ("advance", "record", "observe"):
        return "master: data exchange, recording, guards, loop (Python)"
    if name == "streams.py" and func == "chunk":
        return "master: signal chunks for the kernel (Python)"
    return _SETUP


#: What each row's master exchanges per step (printed with the table).
COUPLING = {
    "a)": "sampled: controller samples the plant at t_k, the plant then steps holding the new command",
    "a'": "as a)",
    "j)": "Jacobi: both FMUs step on the values of t_k, exchanged after the step (one step of delay)",
    "b)": "Jacobi, as j)",
    "c)": "Jacobi, as j) (simulate_ssp exchanges after every step)",
    "d)": "sampled, as a), in one Python loop without FMI",
    "e)": "sampled, as a)",
    "e'": "sampled, as a)",
    "jn": "Jacobi, as j)",
    "t)": "sampled, as a) (the typed path)",
    "t3": "sampled, as a) (the typed path, FMI 3.0)",
    "f)": "sampled, as a)",
    "f'": "sampled, as a); the plant integrated by CVode between the communication points",
    "p)": "Jacobi, as j) (Ecos's fixed-step algorithm)",
    "x)": "sampled, as a); the plant in a server process of ours",
    "y)": "sampled, as a); the plant in a server process of ours",
    "z)": "sampled, as a); the controller's win64 DLL in our win64 server under wine",
}

#: Largest relative difference of plant.a_p from the reference run of its coupling that a row may show.
#: The same Python physics in the same order agrees to rounding (1e-12 covers a few ulp summed over
#: the run); the native twins repeat the Python arithmetic operation by operation (docs/native.md), but
#: call the C library's exp/log/sqrt, which may differ from Python's in the last bit (1e-9).
SAME_PHYSICS, NATIVE_TWIN = 1e-12, 1e-9


def agreement(row: np.ndarray, ref: np.ndarray) -> float:
    """max |row - ref| / max |ref| over the common length (simulate_ssp records after each step)."""
    n = min(row.size, ref.size)
    if n < ref.size - 1:
        raise SimulationError(f"recorded {row.size} samples of plant.a_p against {ref.size}")
    return float(np.max(np.abs(row[:n] - ref[:n])) / max(float(np.max(np.abs(ref[:n]))), 1e-300))


def measure_rows(stop: float, *, repeat: int = 1, log: Any = print
                 ) -> tuple[list[Row], dict[str, float | None], dict[str, Any]]:
    """The comparison table: rows, ratios and notes (agreement of each row with ours, skipped rows).

    Every row is checked to compute the plant acceleration of our master in the same coupling
    (sampled rows against a), Jacobi rows against j)) before its time counts."""
    rows: list[Row] = []
    notes: dict[str, Any] = {"skipped": {}, "agreement": {}}

    with tempfile.TemporaryDirectory(prefix="pvi-bench-") as tmp:
        saved = {k: Path(tmp) / f"{k}.npy" for k in ("a", "j", "b", "c", "d", "e")}

        def add(name: str, worker: str, *, check: tuple[str, str, float] | None = None, **kw: Any) -> None:
            data, rss = _best(repeat, worker, stop, **kw)
            row = _row(name, data, rss)
            if check is not None:
                mine, ref, tol = check
                if not saved[mine].is_file():
                    raise SimulationError(f"row {name}: no plant.a_p recorded to check against ours")
                rel = agreement(np.load(saved[mine]), np.load(saved[ref]))
                notes["agreement"][name] = rel
                if not rel <= tol:
                    raise SimulationError(f"row {name} does not compute what our master computes: plant.a_p "
                                          f"differs by {rel:.3g} of its peak (allowed {tol:g})")
            rows.append(row)
            log(_fmt(row) + ("" if check is None else f"   a_p vs {check[1]}): {notes['agreement'][name]:.1e}"))

        add("a) ours, pythonfmu, [controller, plant]", "ours", save=saved["a"])
        notes["a_max_abs_a_p"] = float(np.max(np.abs(np.load(saved["a"]))))  # 0 before the blow: no check
        add("a) ours, pythonfmu, [plant, controller]", "ours", order="plant,controller")
        add("a') ours, pythonfmu, [controller, plant], Python loop (kernel off)", "ours", kernel=False)
        add("j) ours, pythonfmu, Jacobi", "ours", save=saved["j"], sets=["experiment.algorithm=jacobi"])
        add("b) libcosim (libcosimpy 0.0.6), Jacobi", "libcosim", save=saved["b"], check=("b", "j", SAME_PHYSICS))
        add("t) as a), typed path (a scale: 1.0 connection)", "ours", sets=["connections.0.scale=1.0"])
        try:
            add("c) fmpy.ssp.simulate_ssp, Jacobi", "ssp", save=saved["c"], check=("c", "j", SAME_PHYSICS))
        except Skipped as exc:
            notes["skipped"]["c"] = str(exc)
            log("  c) fmpy.ssp.simulate_ssp: skipped: SSP export not available")
        add("d) plain Python loop, no FMI", "plain", save=saved["d"], check=("d", "a", SAME_PHYSICS))
        notes["a_vs_d_max_rel_diff_a_p"] = notes["agreement"][rows[-1].name]
        try:
            add("e) ours, native C FMUs", "native", save=saved["e"], check=("e", "a", NATIVE_TWIN))
            add("e') ours, native C FMUs, Python loop (kernel off)", "native", kernel=False)
            add("t3) ours, native C FMUs as FMI 3.0 (typed path)", "native3")
        except Skipped as exc:
            notes["skipped"]["e"] = str(exc)
            log("  e) ours, native FMUs: skipped: native FMUs not available")
        if "e" not in notes["skipped"] and NATIVE_ME.is_file():
            add("f) ours, native plant (hammer_native_full), co-simulation", "ours", scenario=NATIVE_FULL)
            add("f') ours, the same plant FMU, Model Exchange + CVode", "ours", scenario=NATIVE_ME)
            notes["native_me_cost_vs_cs"] = rows[-1].us_per_step / rows[-2].us_per_step
            log(f"     Model Exchange (CVode, rtol 1e-6) costs {notes['native_me_cost_vs_cs']:.2f}x the "
                "co-simulation step of the same plant")
        from pvi_cosim.app.bench_peers import peer_rows

        peers = peer_rows()
        if any(ref == "jn" for _, _, ref in peers) and "e)" in {r.name[:2] for r in rows}:
            add("jn) ours, native C FMUs, Jacobi", "native", save=saved.setdefault("jn", Path(tmp) / "jn.npy"),
                sets=["experiment.algorithm=jacobi"])
        for name, worker, ref in peers:
            if ref not in saved or not saved[ref].is_file():
                continue
            try:
                add(name, worker, save=saved.setdefault(worker, Path(tmp) / f"{worker}.npy"),
                    check=(worker, ref, NATIVE_TWIN if "native" in name else SAME_PHYSICS))
            except Skipped as exc:
                notes["skipped"][worker] = str(exc)
                log(f"  {name}: skipped: {exc}")
        _isolated_rows(add, notes, log)
    log("coupling of each row:")
    for key, text in COUPLING.items():
        log(f"  {key} {text}")
    by = {r.name[:2]: r for r in rows}
    a_row = rows[0]
    ratios: dict[str, float | None] = {
        "ours_vs_libcosim": by["b)"].us_per_step / a_row.us_per_step,
        "ours_vs_plain_loop": by["d)"].us_per_step / a_row.us_per_step,
        "native_vs_ours": a_row.us_per_step / by["e)"].us_per_step if "e)" in by else None,
        # the typed path's cost against the Real-only kernel of the same physics (target: at most 1.5)
        "typed_vs_kernel_pythonfmu": by["t)"].us_per_step / a_row.us_per_step,
        "typed_vs_kernel_native": by["t3"].us_per_step / by["e)"].us_per_step if "t3" in by and "e)" in by else None,
    }
    for r in rows:
        if r.name.startswith("p") and "native" in r.name and "e)" in by:
            ratios["native_vs_ecos_native"] = r.us_per_step / by["e)"].us_per_step
    return rows, ratios, notes


def _isolated_rows(add: Any, notes: dict[str, Any], log: Any) -> None:
    """Rows x, y, z: a unit in a server process of ours (docs/fmu-hosts.md, Isolation)."""
    from pvi_cosim.toolchain import native, server

    add("x) ours, pythonfmu, the plant in a server process", "ours", sets=["components.plant.isolation=process"])
    try:
        add("y) ours, native C FMUs, the plant in a server process", "native",
            sets=["components.plant.isolation=process"])
    except Skipped as exc:
        notes["skipped"]["y"] = str(exc)
    if server.wine() is None or native.cross_compiler() is None or server.compiler("win64") is None:
        notes["skipped"]["z"] = "needs wine and x86_64-w64-mingw32-gcc"
        log("  z) wine row: skipped: needs wine and x86_64-w64-mingw32-gcc")
        return
    add("z) ours, native C FMUs, the controller's win64 DLL under wine", "native",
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
    typed = [v for k, v in ratios.items() if k.startswith("typed_vs_kernel") and v is not None]
    log(f"target: the typed path (FMI 3.0, Integer/Boolean) within 1.5x of the Real-only kernel: "
        f"{'met' if typed and max(typed) <= 1.5 else 'NOT met'} ({', '.join(f'{v:.2f}x' for v in typed)})")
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
    for key, fast, slow in (("pythonfmu_plant", a, by.get("x)")), ("native_plant", by.get("e)"), by.get("y)")),
                            ("native_controller_wine", by.get("e)"), by.get("z)"))):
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
