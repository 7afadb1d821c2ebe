"""FMUs in a server process of ours (`isolation: process`) and win64 FMUs under wine (`isolation: wine`).

The same runs in our process and out of it must give the same CSV bytes (every FMI 2.0 and 3.0 type,
conversions, a pythonfmu plant, the C kernel's Real-only path against the Python loop it falls back
to); an FMU that crashes, aborts, exits or hangs (tests/fmus/c/fmi2/Crash2) must end the run with
exit 1 and one line naming the component, the FMU, what happened, the call and the time, with the rows
up to the last completed step written and no server process left; a once-per-process FMU
(tests/fmus/c/fmi2/Once2) runs twice when isolated and is refused, naming the flag, when not.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.core.errors import SimulationError
from pvi_cosim.fmi.fmu import FmuInfo, FmuInstance
from pvi_cosim.fmi.remote import RemoteInstance
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain import native, server

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
pytestmark = pytest.mark.skipif(server.compiler("linux64") is None, reason="no C compiler for the FMU server")

# every input type, a discontinuity at 0.5 and values exact in float32 (as test_general_master.py's)
TABLES = {
    "Feedthrough2": "time,real_in,int_in,bool_in,enum_in\n0,0,1,0,1\n0.5,1,2,1,2\n0.5,3,-3,0,3\n1,4,4,1,1\n",
    "Feedthrough3": "time,f32_in,f64_in,i8_in,u8_in,i16_in,u16_in,i32_in,u32_in,i64_in,u64_in,bool_in,enum_in\n"
                    "0,0,0,-128,255,-32768,65535,-2147483648,4294967295,-9007199254740993,9007199254740993,1,1\n"
                    "0.5,0.5,1,1,2,3,4,5,6,7,8,0,2\n"
                    "0.5,0.25,3,127,0,32767,0,2147483647,0,9007199254740993,0,1,3\n1,1,4,0,1,0,1,0,1,0,1,0,1\n",
}


def _servers_of_this_process() -> list[str]:
    """Server processes started by this test process that still exist (the server's last argv is our pid)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if any(b"fmuserver" in a for a in argv) and str(os.getpid()).encode() in argv and state != "Z":
            found.append(pid)
    return found


def _wine_or_skip() -> None:
    if server.wine() is None:
        pytest.skip("wine is not installed (Debian: apt-get install wine64)")
    if server.compiler("win64") is None:
        pytest.skip("no x86_64-w64-mingw32-gcc for the win64 server (apt-get install gcc-mingw-w64-x86-64)")


@pytest.mark.parametrize("name", ["Feedthrough2", "Feedthrough3"])
def test_isolated_simulate_gives_the_in_process_bytes(c_fmus, tmp_path, name):
    table = tmp_path / "in.csv"
    table.write_text(TABLES[name])
    outs = {}
    for mode in ("in-process", "process"):
        outs[mode] = tmp_path / f"{mode}.csv"
        assert main(["simulate", str(c_fmus[name]), "--input-file", str(table), "-o", str(outs[mode]), "--quiet",
                     "--set", "p_string=hello", "--isolation", mode]) == 0
    assert outs["process"].read_bytes() == outs["in-process"].read_bytes()
    assert len(outs["process"].read_text().splitlines()) == 12  # header and 11 rows: the run happened
    assert not _servers_of_this_process()


@pytest.mark.parametrize("name", ["Feedthrough2", "Feedthrough3"])
def test_win64_builds_under_wine_give_the_linux64_bytes(c_fmus, tmp_path, name):
    """The test FMUs' win64 DLLs (mingw-w64) in our win64 server under wine, every type, FMI 2.0 and 3.0."""
    _wine_or_skip()
    table = tmp_path / "in.csv"
    table.write_text(TABLES[name])
    outs = {}
    for mode in ("in-process", "wine"):
        outs[mode] = tmp_path / f"{mode}.csv"
        assert main(["simulate", str(c_fmus[name]), "--input-file", str(table), "-o", str(outs[mode]), "--quiet",
                     "--set", "p_string=hello", "--isolation", mode]) == 0
    assert outs["wine"].read_bytes() == outs["in-process"].read_bytes()
    assert len(outs["wine"].read_text().splitlines()) == 12


def test_isolated_mixed_system_with_conversions_gives_the_in_process_bytes(c_fmus, tmp_path):
    """Three FMUs (FMI 2.0 and 3.0) with typed connections, conversions and scaling, each in its own server."""
    connections = [{"from": "c2.count", "to": "f3.i32_in"}, {"from": "f3.i32_out", "to": "f2.int_in"},
                   {"from": "f3.echo_f64", "to": "f2.len_in", "scale": 0.001},
                   {"from": "f2.int_out", "to": "f3.f32_in", "convert": "real"},
                   {"from": "f3.f32_out", "to": "f2.bool_in", "convert": "round"}]
    results = {}
    for isolation in (None, "process"):
        comps = {n: {"fmu": str(c_fmus[f])} for n, f in (("c2", "Counter2"), ("f3", "Feedthrough3"),
                                                          ("f2", "Feedthrough2"))}
        if isolation:
            for c in comps.values():
                c["isolation"] = isolation
        doc = {"name": "general", "components": comps, "connections": connections,
               "experiment": {"stop": 1.0, "step": 0.1, "order": ["c2", "f3", "f2"]},
               "record": {"variables": ["c2.count", "f3.i32_out", "f2.int_out", "f2.len_out", "f2.bool_out",
                                        "f3.f32_out", "f2.real_out"]}}
        path = tmp_path / f"s{isolation}.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False))
        out = tmp_path / f"out{isolation}"
        assert main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"]) == 0
        results[isolation] = (out / "default.csv").read_bytes()
    assert results["process"] == results[None]
    assert len(results[None].splitlines()) == 12


def test_pythonfmu_plant_in_a_server_gives_the_hammer_bytes(tmp_path):
    """hammer.yaml's tdc case for 1.5 s (the blow at 1 s), the pythonfmu plant isolated: the same CSV bytes
    as in our process, where the C kernel runs (the isolated run takes the Python loop)."""
    outs = {}
    for mode in ("in-process", "process"):
        scenario = Scenario.load(SCENARIOS / "hammer.yaml", ["experiment.stop=1.5",
                                                             f"components.plant.isolation={mode}"])
        from pvi_cosim.app.runner import run_scenario

        run_scenario(scenario, tmp_path / mode, cases=["tdc"], progress=False, plots=False)
        outs[mode] = (tmp_path / mode / "tdc.csv").read_bytes()
    assert outs["process"] == outs["in-process"]
    assert len(outs["process"].splitlines()) == 1502


def test_remote_unit_values_and_fmu_state(c_fmus):
    """Every FMI 3.0 type set and read through the server, String and Binary included; state round trip."""
    info = FmuInfo(c_fmus["Feedthrough3"])
    argv, env = server.command("linux64")
    with RemoteInstance(info, "f3", argv=argv, env=env, platform="x86_64-linux", host_path=str, timeout=10) as r:
        r.initialize(0.0, 1.0, {"p_string": "héllo", "p_binary": b"\x01\x02\xff"})
        r.set_values({"i8_in": -128, "u64_in": 2**64 - 1, "bool_in": True, "f32_in": 0.25, "i64_in": -(2**63)})
        r.do_step(0.0, 0.1)
        assert r.get_values(["i8_out", "u64_out", "bool_out", "f32_out", "i64_out", "string_len", "binary_len",
                             "binary_sum", "p_string", "p_binary"]) == \
            [-128, 2**64 - 1, True, 0.25, -(2**63), len("héllo".encode()), 3, 258, "héllo", b"\x01\x02\xff"]
    tdc = FmuInfo(native.native_path("NativeTdc"))
    with RemoteInstance(tdc, "tdc", argv=argv, env=env, platform="linux64", host_path=str, timeout=10) as r:
        r.initialize(0.0, 1.0, {"enabled": True})
        ip, op = r.port(["acc_meas_V"]), r.port(["u_valve_V", "H_hat_V"])
        for k in range(20):
            ip.values[0] = 0.01 * k
            r.set_real(ip)
            r.do_step(k * 1e-3, 1e-3)
            r.get_real(op)  # read back with the step (no round trip of its own)
        state = r.get_state()
        before = list(op.values)
        assert before == r.get_reals(["u_valve_V", "H_hat_V"])
        for k in range(20, 40):
            ip.values[0] = -0.3
            r.set_real(ip)
            r.do_step(k * 1e-3, 1e-3)
            r.get_real(op)
        assert list(op.values) != before  # the steps changed the state
        r.set_state(state)
        r.get_real(op)  # after set_state: read from the FMU, not the copy taken with the last step
        assert list(op.values) == before
        r.free_state(state)
    assert not _servers_of_this_process()


CRASHES = [(1, "was killed by SIGSEGV"), (2, "was killed by SIGABRT"), (3, "exited with code 3")]


@pytest.mark.parametrize(("mode", "what"), CRASHES, ids=["segfault", "abort", "exit"])
def test_crash_in_do_step_ends_the_run_in_one_line(c_fmus, tmp_path, capsys, mode, what):
    out = tmp_path / "out.csv"
    rc = main(["simulate", str(c_fmus["Crash2"]), "--isolation", "process", "--set", f"mode={mode}",
               "--step", "0.1", "--stop", "1", "-o", str(out), "--quiet", "--fmu-log"])
    err = capsys.readouterr().err
    assert rc == 1
    assert len(err.strip().splitlines()) == 1, err
    assert f"Crash2: Crash2.fmu: its server process {what} in fmi2DoStep at t = 0.5 s" in err
    assert f"misbehaving now: mode {mode} in fmi2DoStep at t=0.5" in err  # the FMU's last log line
    times = np.loadtxt(out, delimiter=",", skiprows=1)[:, 0]
    assert times[-1] == 0.5 and len(times) == 6  # every step that completed: 0 .. 0.5
    assert not _servers_of_this_process()


@pytest.mark.parametrize(("where", "extra", "call"), [
    ("step", ["--set", "mode=4"], "in fmi2DoStep at t = 0.5 s"),
    ("initialization", ["--set", "mode=4", "--set", "phase=1"], "in initialization at t = 0 s"),
    ("instantiate", [], "in fmi2Instantiate"),
])
def test_hang_ends_the_run_after_the_step_timeout(c_fmus, tmp_path, capsys, monkeypatch, where, extra, call):
    """The step watchdog (which would end this very process) leaves a waiting server call to its own timeout."""
    if where == "instantiate":
        monkeypatch.setenv("PVI_TEST_CRASH_INSTANTIATE", "4")
    out = tmp_path / "out.csv"
    rc = main(["simulate", str(c_fmus["Crash2"]), "--isolation", "process", *extra, "--step", "0.1",
               "--stop", "1", "-o", str(out), "--quiet", "--step-timeout", "1"])
    err = capsys.readouterr().err
    assert rc == 1
    assert len(err.strip().splitlines()) == 1, err
    assert "its server process did not answer within the step timeout of 1 s" in err and call in err, err
    assert "Crash2: mode 4" in err  # what the FMU printed on stderr before it hung
    rows = out.read_text().splitlines()
    assert len(rows) == {"step": 7, "initialization": 1, "instantiate": 1}[where]
    assert not _servers_of_this_process()


def _once_scenario(tmp_path: Path, fmu: Path, isolation: str | None) -> Path:
    comps = {n: {"fmu": str(fmu), **({"isolation": isolation} if isolation else {})} for n in ("a", "b")}
    table = tmp_path / "u.csv"
    table.write_text("time,u\n0,0\n0.2,0\n0.2,1.5\n0.5,1.5\n")  # a step to 1.5 at 0.2
    doc = {"name": "once", "components": comps, "connections": [{"from": "a.y", "to": "b.u"}],
           "inputs": {"drive.u": ["a.u"]}, "disturbances": {"drive": {"kind": "table", "path": str(table)}},
           "experiment": {"stop": 0.5, "step": 0.1, "order": ["a", "b"]},
           "record": {"variables": ["a.y", "b.y"]}}
    path = tmp_path / f"once_{isolation}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_once_per_process_fmu_runs_twice_isolated_and_is_refused_in_process(c_fmus, tmp_path, capsys):
    info = FmuInfo(c_fmus["Once2"])
    assert info.model_description.coSimulation.canBeInstantiatedOnlyOncePerProcess
    # the FMU really cannot live twice in one process: the second instantiation fails
    with FmuInstance(info, "first"), pytest.raises(SimulationError, match="cannot instantiate"):
        FmuInstance(info, "second")
    rc = main(["run", str(_once_scenario(tmp_path, c_fmus["Once2"], None)), "--out", str(tmp_path / "o1"),
               "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2 and 'canBeInstantiatedOnlyOncePerProcess="true"' in err and "components.b" in err, err
    assert not (tmp_path / "o1" / "default.csv").exists()  # refused before the run
    rc = main(["run", str(_once_scenario(tmp_path, c_fmus["Once2"], "process")), "--out", str(tmp_path / "o2"),
               "--quiet", "--no-plots"])
    assert rc == 0, capsys.readouterr().err
    data = np.loadtxt(tmp_path / "o2" / "default.csv", delimiter=",", skiprows=1)
    names = (tmp_path / "o2" / "default.csv").read_text().splitlines()[0].split(",")
    a, b = data[:, names.index("a.y")], data[:, names.index("b.y")]
    assert a.max() == 3.0 and np.array_equal(b, 2.0 * a)  # y = 2u in each; b reads a's output of the same step


def _without_linux64(fmu: Path, out: Path) -> Path:
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if not item.filename.startswith(("binaries/linux64/", "binaries/x86_64-linux/")):
                dst.writestr(item, src.read(item))
    return out


def test_win64_only_native_controller_gives_the_linux64_bytes_under_wine(tmp_path, capsys):
    _wine_or_skip()
    if native.cross_compiler() is None:
        pytest.skip("the native FMUs have no win64 DLL without x86_64-w64-mingw32-gcc")
    win_only = _without_linux64(native.native_path("NativeTdc"), tmp_path / "NativeTdcWin64.fmu")
    outs = {}
    for name, overrides in (("linux64", []), ("win64", ["--set", f"components.controller.fmu={win_only}"])):
        rc = main(["run", str(SCENARIOS / "hammer_native_controller.yaml"), "--out", str(tmp_path / name),
                   "--quiet", "--no-plots", "--set", "experiment.stop=2", *overrides])
        assert rc == 0
        outs[name] = {c: (tmp_path / name / f"{c}.csv").read_bytes() for c in ("passive", "tdc")}
    assert outs["win64"] == outs["linux64"]
    notes = [line for line in capsys.readouterr().err.splitlines() if "wine" in line]
    assert notes == ["pvi-cosim: note: controller: NativeTdcWin64.fmu has no linux64 binary; running its win64 "
                     "binary under wine, in a server process"]


def test_win64_crash_under_wine_is_reported(c_fmus, tmp_path, capsys):
    _wine_or_skip()
    out = tmp_path / "out.csv"
    rc = main(["simulate", str(c_fmus["Crash2"]), "--isolation", "wine", "--set", "mode=1", "--step", "0.1",
               "--stop", "1", "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 1 and len(err.strip().splitlines()) == 1, err
    assert "its server process crashed with exception 0xc0000005 (access violation) in fmi2DoStep at t = 0.5 s" in err
    assert len(out.read_text().splitlines()) == 7


def test_win64_only_fmu_without_wine_is_refused_with_advice(c_fmus, tmp_path, capsys, monkeypatch):
    win_only = _without_linux64(c_fmus["Counter2"], tmp_path / "Counter2.fmu")
    monkeypatch.setattr(server, "wine", lambda: None)
    rc = main(["simulate", str(win_only), "-o", str(tmp_path / "o.csv"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "Counter2.fmu has no linux64 binary but a win64 one (it has win64)" in err
    assert "apt-get install wine64" in err
    nothing = tmp_path / "none.fmu"
    with zipfile.ZipFile(c_fmus["Counter2"]) as src, zipfile.ZipFile(nothing, "w") as dst:
        dst.writestr("modelDescription.xml", src.read("modelDescription.xml"))
        dst.writestr("binaries/darwin64/Counter2.dylib", b"")
    rc = main(["simulate", str(nothing), "-o", str(tmp_path / "o.csv"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "none.fmu has no binary for this platform (linux64; it has darwin64)" in err, err


def test_ctrl_c_twice_ends_a_run_stuck_in_an_isolated_fmu(c_fmus, tmp_path):
    """No step timeout: the first Ctrl-C asks the run to stop after the step, the second breaks the wait
    for the server, which is then killed at once (its reply could never be matched to a request again)."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "out.csv"
    proc = subprocess.Popen([sys.executable, "-m", "pvi_cosim", "simulate", str(c_fmus["Crash2"]), "--isolation",
                             "process", "--set", "mode=4", "--step", "0.1", "--stop", "1", "-o", str(out), "--quiet"],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any(f" {proc.pid}" in line for line in _server_lines()) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.0)  # the server is inside the doStep at 0.5 that never returns
    proc.send_signal(signal.SIGINT)
    time.sleep(0.5)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=30)[1]
    assert proc.returncode == 130, err
    assert time.monotonic() - t0 < 5  # killed, not waited for
    assert "interrupted" in err and len(err.strip().splitlines()) == 1, err
    assert out.is_file(), err
    assert len(out.read_text().splitlines()) == 7  # rows 0 .. 0.5
    assert not any(f" {proc.pid}" in line for line in _server_lines())


def _server_lines() -> list[str]:
    """`pid cmdline` of every live FMU server (the last argument is the master's pid)."""
    lines = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if any("fmuserver" in a for a in argv) and state != "Z":
            lines.append(f"{pid} {' '.join(argv)}")
    return lines


@pytest.mark.parametrize(("name", "extra"), [("Terminate2", []), ("Terminate3", []),
                                             ("Array3", ["--record", "y", "n", "--stop", "0.3"])])
def test_termination_and_arrays_out_of_process_as_in_process(c_fmus, tmp_path, capsys, name, extra):
    """fmi2Discard + fmi2Terminated and FMI 3.0 terminateSimulation end the run early (exit 0, a note), and
    FMI 3.0 array outputs are one column per element, through the server as in our process."""
    outs = {}
    for mode in ("in-process", "process"):
        outs[mode] = tmp_path / f"{mode}.csv"
        assert main(["simulate", str(c_fmus[name]), "--stop", "1", "--step", "0.1", *extra, "-o", str(outs[mode]),
                     "--quiet", "--isolation", mode]) == 0
        err = capsys.readouterr().err
        assert ("finished early" in err) == name.startswith("Terminate"), err
    assert outs["process"].read_bytes() == outs["in-process"].read_bytes()
