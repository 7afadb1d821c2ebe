"""No leaks: 200 tiny runs (ok, failing FMUs, unstable, interrupted, broken FMU, bad input) in one
process leave no file descriptors, temporary folders, threads or loaded FMU libraries behind."""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.core.system import Component, Connection, System, VarRef
from pvi_cosim.cosim.master import simulate
from pvi_cosim.fmi import fmu as fmu_module

ROOT = Path(__file__).resolve().parents[2]


def _rss_kb() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def _deleted_libraries() -> set[str]:
    """Shared objects still mapped although their (extracted, since removed) file is gone."""
    out = set()
    for line in Path("/proc/self/maps").read_text().splitlines():
        parts = line.split(None, 5)
        if len(parts) == 6 and parts[5].endswith("(deleted)") and ".so" in parts[5]:
            out.add(parts[5])
    return out


def _children() -> list[str]:
    """Live processes whose parent is this one (FMU servers of isolated runs must all be gone)."""
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == str(os.getpid()) and fields[0] != "Z":
            out.append(pid)
    return out


def _broken_copy(src: Path, dst: Path) -> Path:
    """The FMU without its binary: the model description reads fine; the run is refused before anything
    is instantiated, naming the platforms it has (fmi.platforms)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item.filename))
    return dst


def _scenario(tmp: Path, name: str, bad: Path, plant: Path, isolation: str | None = None, **params: object) -> Path:
    where = {"isolation": isolation} if isolation else {}
    doc = {"name": name,
           "components": {"bad": {"fmu": str(bad), "parameters": {"fault_at": 0.02, **params}, **where},
                          "plant": {"fmu": str(plant), "parameters": {"x0": 1.0}}},
           "connections": [{"from": "plant.x", "to": "bad.u"}],
           "experiment": {"stop": 0.05, "step": 0.01, "order": ["bad", "plant"]},
           "record": {"variables": ["bad.y", "plant.x"]}}
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_200_runs_leak_no_descriptors_folders_threads_or_libraries(tmp_path, test_fmus, monkeypatch, capsys):
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))  # FmuInstance extracts here
    fmus = dict(test_fmus)
    broken = _broken_copy(fmus["Accumulator"], tmp_path / "Broken.fmu")
    out = tmp_path / "out"
    runs = [  # (argv or callable, expected exit code)
        (["run", str(_scenario(tmp_path, "ok", fmus["Faulty"], fmus["Accumulator"], mode=0))], 0),
        (["run", str(_scenario(tmp_path, "discard", fmus["Faulty"], fmus["Accumulator"], mode=1))], 1),
        (["run", str(_scenario(tmp_path, "fatal", fmus["Faulty"], fmus["Accumulator"], mode=2))], 1),
        (["run", str(_scenario(tmp_path, "nan", fmus["Faulty"], fmus["Accumulator"], mode=3))], 1),
        (["run", str(_scenario(tmp_path, "initfatal", fmus["Faulty"], fmus["Accumulator"], mode=7))], 1),
        (["run", str(ROOT / "scenarios" / "hammer.yaml"), "--case", "tdc", "--set", "experiment.stop=0.05"], 0),
        (["run", str(_scenario(tmp_path, "broken", fmus["Faulty"], broken))], 2),
        (["run", str(_scenario(tmp_path, "badinput", fmus["Faulty"], fmus["Accumulator"], nope=1))], 2),
        # the failing FMU in a server process of ours: pipes, its stderr file and the process must go too
        (["run", str(_scenario(tmp_path, "isofatal", fmus["Faulty"], fmus["Accumulator"], "process", mode=2))], 1),
        ("interrupt", 130),
    ]
    system = System([Component("bad", fmus["Faulty"], {"mode": 0}), Component("plant", fmus["Accumulator"], {})],
                    [Connection(VarRef("plant", "x"), VarRef("bad", "u"))], {}, order=["bad", "plant"])

    def ctrl_c(done: int, total: int) -> None:
        if done >= 2:
            raise KeyboardInterrupt

    def one(i: int) -> None:
        args, expected = runs[i % len(runs)]
        if args == "interrupt":
            r = simulate(system, stop=0.05, step=0.01, progress=ctrl_c, step_timeout=30.0)
            assert r.status == "interrupted", r.message
            return
        with contextlib.redirect_stdout(io.StringIO()):
            rc = main([*args, "--out", str(out), "--quiet", "--no-plots", "--step-timeout", "30"])
        assert rc == expected, (args, capsys.readouterr().err)

    for i in range(len(runs)):  # warm up: imports, caches, the built-in FMUs' build check
        one(i)
    capsys.readouterr()
    fds0, libs0, threads0 = len(os.listdir("/proc/self/fd")), _deleted_libraries(), threading.active_count()
    abandoned0, rss0 = len(fmu_module._ABANDONED), _rss_kb()
    children0 = set(_children())  # earlier tests' processes (a dask cluster, say) are not ours to count

    for i in range(200):
        one(i)

    fds1, libs1, threads1 = len(os.listdir("/proc/self/fd")), _deleted_libraries(), threading.active_count()
    abandoned1, rss1 = len(fmu_module._ABANDONED), _rss_kb()
    with capsys.disabled():
        print(f"\n200 runs: RSS {rss0 / 1024:.1f} -> {rss1 / 1024:.1f} MB, fds {fds0} -> {fds1}, "
              f"mapped deleted libraries {len(libs0)} -> {len(libs1)}, fatal FMUs abandoned {abandoned1 - abandoned0}")
    assert fds1 <= fds0
    assert not list(private.iterdir()), "extracted FMU folders left behind"
    assert threads1 <= threads0, "watchdog threads left running"
    assert set(_children()) <= children0, "FMU server processes left running"
    # Every instance's library is unloaded except those of FMUs that reported fmi2Fatal, which the
    # standard forbids freeing: a Python FMU's linux64 binary is two files, the shim and the export
    # layer it loads (docs/fmu-hosts.md), so two mapped copies each.
    fatal = sum(1 for i in range(200) if any(x in str(runs[i % len(runs)][0]) for x in ("/fatal.yaml", "initfatal")))
    assert abandoned1 - abandoned0 == fatal
    new = libs1 - libs0
    assert len(new) <= 2 * (abandoned1 - abandoned0)
    assert sum(1 for lib in new if "_python.so" in lib) <= abandoned1 - abandoned0
    assert not any("Accumulator" in lib or "PviPlant" in lib for lib in libs1 - libs0)  # earlier tests may hold theirs
    # pythonfmu keeps some of each instance's Python objects (measured ~30 KB per run); bound it.
    assert rss1 - rss0 < 64 * 1024, f"RSS grew by {(rss1 - rss0) / 1024:.1f} MB"


@pytest.mark.parametrize("mode", [1, 2])
def test_failed_instances_remove_their_folders(tmp_path, test_fmus, monkeypatch, mode):
    private = tmp_path / "tmp"
    private.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(private))
    s = System([Component("bad", test_fmus["Faulty"], {"mode": mode, "fault_at": 0.0}),
                Component("plant", test_fmus["Accumulator"], {})],
               [Connection(VarRef("plant", "x"), VarRef("bad", "u"))], {}, order=["bad", "plant"])
    r = simulate(s, stop=0.02, step=0.01, signals={})
    assert r.status == "failed" and np.isfinite(r.time).all()
    assert not list(private.iterdir())
