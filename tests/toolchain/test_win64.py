"""The native FMUs' win64 DLLs, run for real: a C host of our own, cross-compiled, under wine.

tests/c_host/loop_host.c is compiled twice, with gcc (dlopen) and with x86_64-w64-mingw32-gcc
(LoadLibraryA/GetProcAddress). Both run the closed-loop hammer case (NativeTdc + NativePviPlant,
a -200 N blow at 1 s, 2500 steps of 1 ms; the linear plant of hammer_native.yaml and the full one of
hammer_native_full.yaml, both with the sensor chain's noise on) on the same FMUs, FMI 2.0 and FMI 3.0,
the linux64 one natively and the win64 one under wine; numbers cross as IEEE-754 bit patterns. The outputs must agree
to 1e-12 relative (measured: bit-identical, docs/fmu-hosts.md). The linux64 run must also be our
master's run of scenarios/hammer_native.yaml (the same loop), so the host runs the real case.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description

from pvi_cosim.app.runner import run_scenario
from pvi_cosim.scenario.schema import Scenario
from pvi_cosim.toolchain import native

HOST = Path(__file__).parents[1] / "c_host" / "loop_host.c"
HEADERS = Path(fmpy.__file__).parent / "c-code"
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
STEPS, H = 2500, 1e-3
OUTPUTS = ["acc_payload", "z_payload", "p_chamber", "acc_meas_V", "mdot_in"]
TDC = {"M_bar_prime": 0.04, "zeta_des": 1.0, "f_des": 3.50141, "f_leak": 0.1}  # hammer_native.yaml's tdc case

pytestmark = pytest.mark.skipif(native.compiler() is None, reason="no C compiler for the native FMUs")


def _wine() -> str | None:
    return shutil.which("wine64") or shutil.which("wine") or (
        "/usr/lib/wine/wine64" if os.access("/usr/lib/wine/wine64", os.X_OK) else None)


def _bits(x: float) -> str:
    return struct.pack(">d", x).hex()


def _unbits(text: str) -> float:
    return struct.unpack(">d", bytes.fromhex(text))[0]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[int, dict[str, Path]]:
    if native.cross_compiler() is None:
        pytest.skip(f"no {native.WIN64_CC}: native FMUs are built without win64 DLLs "
                    "(apt-get install gcc-mingw-w64-x86-64)")
    out = tmp_path_factory.mktemp("win64")
    unzipped: dict[int, dict[str, Path]] = {}
    for fmi in (2, 3):
        unzipped[fmi] = {}
        for name, fmu in native.build_native(out / f"fmi{fmi}", fmi=fmi).items():
            with zipfile.ZipFile(fmu) as z:
                z.extractall(out / f"u{fmi}" / name)
            unzipped[fmi][name] = out / f"u{fmi}" / name
    return unzipped


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("loop_host")
    flags = ["-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", f"-I{HEADERS}"]
    cc, win_cc = native.compiler(), native.cross_compiler()
    assert cc is not None and win_cc is not None
    subprocess.run([cc, *flags, "-o", str(out / "loop_host"), str(HOST), "-ldl", "-lm"], check=True)
    # -static: the host exe needs no mingw runtime DLL under wine
    subprocess.run([win_cc, *flags, "-static", "-o", str(out / "loop_host.exe"), str(HOST)], check=True)
    return {"linux": out / "loop_host", "win": out / "loop_host.exe"}


FULL = {"F_hyst": 5.0, "k_hyst": 1e5}  # hammer_native_full.yaml's plant, with polytropic_chamber on
# hammer_native.yaml's sensor chain (noise PSD, IEPE high-pass, converter noise; x1 gain and 16 bits are the
# defaults). The host sets no Integer, so the noise seed stays 0; its master run below sets 0 too.
RIG = {"acc_noise_density": 1.0e-14, "f_hp_sensor": 0.0159, "adc_noise_V": 0.000534}


def _args(fmi: int, dirs: dict[str, Path], to_path, full: bool = False) -> list[str]:  # noqa: ANN001
    plant, ctrl = (read_model_description(str(dirs[n])) for n in ("NativePviPlant", "NativeTdc"))
    pv = {v.name: v.valueReference for v in plant.modelVariables}
    cv = {v.name: v.valueReference for v in ctrl.modelVariables}
    token = (lambda md: md.guid) if fmi == 2 else (lambda md: md.instantiationToken)
    args = [str(fmi), to_path(dirs["NativePviPlant"]), "NativePviPlant", token(plant),
            to_path(dirs["NativeTdc"]), "NativeTdc", token(ctrl), str(STEPS), _bits(H)]
    for name, value in TDC.items():
        args += ["-C", f"{cv[name]}={_bits(value)}"]
    for name, value in RIG.items():
        args += ["-P", f"{pv[name]}={_bits(value)}"]
    if full:
        args += ["-B", f"{pv['polytropic_chamber']}=1"]
        for name, value in FULL.items():
            args += ["-P", f"{pv[name]}={_bits(value)}"]
    args += ["-w", f"{pv['acc_meas_V']},{cv['acc_meas_V']},{cv['u_valve_V']},{pv['u_valve_V']}",
             "-F", str(pv["F_dist"]), "-k", ",".join(_bits(x) for x in (1.0, -200.0, 0.008)),
             "-o", ",".join(str(pv[n]) for n in OUTPUTS)]
    return args


def _parse(stdout: str) -> np.ndarray:
    rows = [[_unbits(x) for x in line.strip().split(",")] for line in stdout.splitlines() if line.strip()]
    return np.array(rows)


def _run_linux(hosts: dict[str, Path], fmi: int, dirs: dict[str, Path], full: bool) -> np.ndarray:
    done = subprocess.run([str(hosts["linux"]), *_args(fmi, dirs, str, full)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    return _parse(done.stdout)


def _run_wine(hosts: dict[str, Path], fmi: int, dirs: dict[str, Path], prefix: Path, full: bool) -> np.ndarray:
    wine = _wine()
    if wine is None:
        pytest.skip("wine is not installed (Debian: apt-get install wine64): the win64 DLLs cannot be run here")
    # a fresh prefix in a temp folder, no debug chatter, no Mono/Gecko install prompts
    env = {**os.environ, "WINEDEBUG": "-all", "WINEPREFIX": str(prefix), "WINEDLLOVERRIDES": "mscoree,mshtml="}
    env.pop("DISPLAY", None)
    args = _args(fmi, dirs, lambda p: "Z:" + str(p).replace("/", "\\"), full)
    done = subprocess.run([wine, str(hosts["win"]), *args],
                          capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return _parse(done.stdout)


@pytest.fixture(scope="module")
def runs(fmus, hosts, tmp_path_factory: pytest.TempPathFactory) -> dict[tuple, np.ndarray]:  # noqa: ANN001
    prefix = tmp_path_factory.mktemp("wineprefix")
    out = {}
    for fmi in (2, 3):
        for full in (False, True):
            out["linux", fmi, full] = _run_linux(hosts, fmi, fmus[fmi], full)
            out["win", fmi, full] = _run_wine(hosts, fmi, fmus[fmi], prefix, full)
    return out


@pytest.mark.parametrize("full", [False, True], ids=["linear", "full"])
@pytest.mark.parametrize("fmi", [2, 3])
def test_win64_dlls_under_wine_equal_linux64(runs, fmi: int, full: bool) -> None:  # noqa: ANN001
    lin, win = runs["linux", fmi, full], runs["win", fmi, full]
    assert lin.shape == (STEPS + 1, len(OUTPUTS) + 1)
    assert np.max(np.abs(lin[:, 1])) > 1.0  # the blow happened (payload acceleration in m/s2)
    assert np.std(lin[100:900, 4]) > 3e-4  # the sensor noise is on before the blow (0.53 mV converter noise)
    # Same C code, -ffp-contract=off; this path uses +-*/, fabs, ceil and the host's cos (the blow),
    # pow(1, n) = 1 for the polytropic start, and the C runtime's log, sqrt, sin, cos and pow(x, 2) for the
    # sensor noise (glibc against wine's msvcrt): the bound is the issue's; measured 0 (bit-identical)
    np.testing.assert_allclose(win, lin, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("full", [False, True], ids=["linear", "full"])
def test_fmi3_twins_give_the_fmi2_numbers(runs, full: bool) -> None:  # noqa: ANN001
    np.testing.assert_allclose(runs["linux", 3, full], runs["linux", 2, full], rtol=1e-12, atol=1e-300)
    assert not np.array_equal(runs["linux", 2, True], runs["linux", 2, False])  # the full model is on


def test_loop_host_runs_the_hammer_scenario(runs, tmp_path: Path) -> None:  # noqa: ANN001
    """The C host's loop is our master's `sampled` loop: hammer_native.yaml's tdc case, same numbers."""
    # the host has no levelling FMU (the pythonfmu one): switched off here, its input stays 0 in the host
    scenario = Scenario.load(SCENARIOS / "hammer_native.yaml", [
        f"experiment.stop={STEPS * H}", "components.plant.parameters.noise_seed=0",
        "components.levelling.parameters.enabled=false"])
    run = run_scenario(scenario, tmp_path, cases=["tdc"], progress=False, plots=False)
    master = np.asarray(run.cases[0].result.columns["plant.acc_payload"])
    host = runs["linux", 2, False][:, 1]
    assert master.shape == host.shape
    # numpy's sin for the hammer force against the C library's: last-bit differences at most
    assert np.sqrt(np.mean((master - host) ** 2)) <= 1e-9 * np.sqrt(np.mean(master**2))


@pytest.mark.parametrize("fmi", [2, 3])
def test_dlls_import_only_the_c_runtime(fmus, fmi: int) -> None:  # noqa: ANN001
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if objdump is None:
        pytest.skip("no x86_64-w64-mingw32-objdump (binutils-mingw-w64-x86-64) to list the DLL imports")
    folder = native.PLATFORMS[fmi][1]
    for name, unzip in fmus[fmi].items():
        dump = subprocess.run([objdump, "-p", str(unzip / "binaries" / folder / f"{name}.dll")], check=True,
                              capture_output=True, text=True).stdout
        imports = {line.split(":", 1)[1].strip().lower() for line in dump.splitlines() if "DLL Name:" in line}
        assert imports == {"kernel32.dll", "msvcrt.dll"}, (name, imports)
