"""The wheel works on its own: built from the checkout, installed (not editable) into a fresh venv,
it builds the built-in and native FMUs into the user's cache and runs a copied scenario from a
folder outside the repository, with the same bytes as the checkout's run.

Slow (a venv and the dependencies from pip's cache, about 2 min on 2 cores): CI runs it; skip it
locally with `pytest --skip-wheel` or PVI_COSIM_SKIP_WHEEL=1.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pvi_cosim.app.cli import main

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.wheel


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:  # noqa: ANN003
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=900, **kw)
    assert p.returncode == 0, f"{' '.join(cmd)} exited {p.returncode}:\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}"
    return p


def test_wheel_in_a_fresh_venv_runs_a_scenario_from_elsewhere(tmp_path):
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", str(ROOT), "-w", str(dist)])
    (wheel,) = dist.glob("pvi_cosim-*.whl")
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    _run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", str(wheel)])

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(ROOT / "scenarios" / "hammer.yaml", elsewhere / "hammer.yaml")
    env = {k: v for k, v in os.environ.items() if k not in ("PVI_COSIM_BUILD_DIR", "PYTHONPATH")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    args = ["run", "hammer.yaml", "--set", "experiment.stop=1.5", "--case", "tdc", "--quiet", "--no-plots"]
    _run([str(venv / "bin" / "pvi-cosim"), *args, "--out", "out"], cwd=elsewhere, env=env)
    _run([str(venv / "bin" / "pvi-cosim"), "build", "--native"], cwd=elsewhere, env=env)

    # the installed package ran, not the checkout, and cached its FMUs in the user's cache
    where = _run([str(venv / "bin" / "python"), "-c", "import pvi_cosim, sys; print(pvi_cosim.__file__)"],
                 cwd=elsewhere, env=env).stdout.strip()
    assert Path(where).is_relative_to(venv)
    cache = tmp_path / "cache" / "pvi-cosim" / "fmus"
    assert {"PviPlant.fmu", "TdcController.fmu"} <= {p.name for p in cache.iterdir()}
    assert list(cache.rglob("NativePviPlant.fmu"))

    # the same case from the checkout: the same bytes (the blow at 1 s is inside the 1.5 s run)
    here = tmp_path / "checkout"
    assert main(["run", str(ROOT / "scenarios" / "hammer.yaml"), *args[2:], "--out", str(here)]) == 0
    ours, theirs = (here / "tdc.csv").read_bytes(), (elsewhere / "out" / "tdc.csv").read_bytes()
    assert ours == theirs
    assert len(ours.splitlines()) == 1502  # header + 1501 rows: not an empty record
