"""The built-in FMUs run in a C host with no Python of its own (pvi_cosim.toolchain.shim, docs/fmu-hosts.md).

tests/c_host/host.c is compiled with gcc against fmpy's FMI 2.0 headers. It dlopen()s the FMU's
binary with RTLD_LOCAL, like FMIL-based tools, and runs the full calling sequence for 1000 steps
of 1 ms under a minimal environment (PATH=/usr/bin:/bin and nothing else). Its outputs must match
the same run through fmpy in this process: same code, same doubles.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from pvi_cosim.toolchain import build, lean, shim

HOST_SOURCE = Path(__file__).parents[1] / "c_host" / "host.c"
FMI_HEADERS = Path(fmpy.__file__).parent / "c-code"
STEPS = 1000
STEP = 1e-3
MINIMAL_ENV = {"PATH": "/usr/bin:/bin"}

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the C-host patch is for linux64")


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cc = shim.compiler()
    if cc is None:
        pytest.skip("no C compiler to build the test host")
    exe = tmp_path_factory.mktemp("c_host") / "host"
    subprocess.run([cc, "-std=c11", "-O1", "-Wall", "-Wextra", "-Werror", f"-I{FMI_HEADERS}", "-o", str(exe),
                    str(HOST_SOURCE), "-ldl"], check=True, capture_output=True, text=True)
    return exe


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    reason = shim.unavailable_reason()
    if reason is not None:
        pytest.skip(f"FMUs built here have no C-host support: {reason}")
    return build.build_all(tmp_path_factory.mktemp("c_host_fmus"))


def _unzip(fmu: Path, dest: Path) -> Path:
    with zipfile.ZipFile(fmu) as z:
        z.extractall(dest)
    return dest


def _vrs(md, names: list[str]) -> list[int]:  # noqa: ANN001
    by_name = {v.name: v.valueReference for v in md.modelVariables}
    return [by_name[n] for n in names]


def _run_host(host: Path, fmu_dir: Path, md, params: dict[int, float], inputs: list[int],  # noqa: ANN001
              values: np.ndarray, outputs: list[int], tmp_path: Path) -> np.ndarray:
    table = tmp_path / "inputs.txt"
    table.write_text("".join(" ".join(f"{x:.17g}" for x in row) + "\n" for row in values))
    cmd = [str(host), str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, str(STEPS), repr(STEP)]
    for vr, value in params.items():
        cmd += ["-p", f"{vr}={value:.17g}"]
    cmd += ["-i", ",".join(map(str, inputs)), "-f", str(table), "-o", ",".join(map(str, outputs))]
    done = subprocess.run(cmd, env=MINIMAL_ENV, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, f"host failed ({done.returncode}):\n{done.stderr}"
    lines = done.stdout.strip().splitlines()
    assert lines[0] == "time," + ",".join(map(str, outputs))
    return np.array([[float(x) for x in line.split(",")] for line in lines[1:]])


def _run_fmpy(fmu_dir: Path, md, params: dict[int, float], inputs: list[int],  # noqa: ANN001
              values: np.ndarray, outputs: list[int]) -> np.ndarray:
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(fmu_dir), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="reference")
    slave.instantiate()
    try:
        slave.setupExperiment(startTime=0.0)
        if params:
            slave.setReal(list(params), list(params.values()))
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        rows = [[0.0, *slave.getReal(outputs)]]
        for k in range(STEPS):
            slave.setReal(inputs, [float(x) for x in values[k]])
            slave.doStep(k * STEP, STEP)
            rows.append([(k + 1) * STEP, *slave.getReal(outputs)])
        slave.terminate()
    finally:
        slave.freeInstance()
    return np.array(rows)


def _compare(host: Path, fmu: Path, params: dict[str, float], inputs: list[str], values: np.ndarray,
             outputs: list[str], tmp_path: Path) -> np.ndarray:
    md = read_model_description(str(fmu))
    pvr = dict(zip(_vrs(md, list(params)), params.values(), strict=True))
    ivr, ovr = _vrs(md, inputs), _vrs(md, outputs)
    c_rows = _run_host(host, _unzip(fmu, tmp_path / "c"), md, pvr, ivr, values, ovr, tmp_path)
    py_rows = _run_fmpy(_unzip(fmu, tmp_path / "py"), md, pvr, ivr, values, ovr)
    assert c_rows.shape == (STEPS + 1, len(outputs) + 1)
    np.testing.assert_allclose(c_rows, py_rows, rtol=1e-12, atol=0.0)
    return c_rows


def _sensor_signal() -> np.ndarray:
    # A deterministic accelerometer signal in volts: two tones and a step.
    t = np.arange(STEPS) * STEP
    return (0.02 * np.sin(2 * math.pi * 7.0 * t) + 0.01 * np.sin(2 * math.pi * 31.0 * t) + 0.005 * (t >= 0.4))[:, None]


def test_plant_with_constant_valve_voltage(host: Path, fmus: dict[str, Path], tmp_path: Path) -> None:
    values = np.ones((STEPS, 1))  # V_valve = 1 V
    rows = _compare(host, fmus["PviPlant"], {"m_p": 90.0}, ["V_valve"], values,
                    ["acc_sensor", "a_p", "v_p", "x_p", "P_chamber", "mdot", "m_gas"], tmp_path)
    assert rows[-1, 4] > 0.0  # the payload rose: the run did something


@pytest.mark.parametrize("name", ["TdcController", "PidController"])
def test_controller_on_fixed_sensor_sequence(host: Path, fmus: dict[str, Path], tmp_path: Path, name: str) -> None:
    outputs = ["V_valve", "v_est", "a_est"]
    rows = _compare(host, fmus[name], {}, ["acc_sensor"], _sensor_signal(), outputs, tmp_path)
    assert np.any(rows[:, 1] != 0.0)


def test_c_host_fmus_have_the_lean_export_layer(fmus: dict[str, Path]) -> None:
    # The default layer is the lean one; where it cannot be built the FMUs keep pythonfmu's (warned).
    expected = "lean" if lean.layer() == "lean" and lean.unavailable_reason() is None else "pythonfmu"
    assert {lean.layer_of(p) for p in fmus.values()} == {expected}


def test_host_has_no_python_and_fmu_binary_is_the_shim(host: Path, fmus: dict[str, Path], tmp_path: Path) -> None:
    """The host links no Python; the FMU's <model>.so (the shim) neither; the layer behind it needs libpython."""
    tool = shim.patchelf()
    assert tool is not None

    def needed(path: Path) -> str:
        return subprocess.run([tool, "--print-needed", str(path)], capture_output=True, text=True, check=True).stdout

    assert "python" not in needed(host)
    unzip = _unzip(fmus["PviPlant"], tmp_path / "u")
    assert "python" not in needed(unzip / "binaries/linux64/PviPlant.so")
    assert "libpython" in needed(unzip / "binaries/linux64/PviPlant_python.so")
    assert shim.is_patched(fmus["TdcController"])


def test_unpatched_fmu_fails_in_c_host(host: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Without the patch the C host hits pythonfmu issue #202; the build warns once and goes on."""
    if shim.unavailable_reason() is not None:
        pytest.skip(shim.unavailable_reason())
    monkeypatch.setattr(shim, "unavailable_reason", lambda: "disabled by the test")
    monkeypatch.setattr(build, "_warned", set())
    script = build.FMU_SOURCES / build.BUILTIN["PviPlant"] / "PviPlant.py"
    with pytest.warns(RuntimeWarning, match="disabled by the test"):
        fmu = build.build_script(script, tmp_path / "PviPlant.fmu", build.source_files("PviPlant")[1:])
    assert not shim.is_patched(fmu)
    md = read_model_description(str(fmu))
    fmu_dir = _unzip(fmu, tmp_path / "u")
    done = subprocess.run([str(host), str(fmu_dir), "PviPlant", md.guid, "1", "0.001"], env=MINIMAL_ENV,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 3
    assert "undefined symbol" in done.stderr


def _instantiate_fails(host: Path, fmu: Path, tmp_path: Path, env: dict[str, str]) -> str:
    """Run `fmu` in the C host under `env`: fmi2Instantiate must return NULL, the host must live on to say so."""
    md = read_model_description(str(fmu))
    fmu_dir = _unzip(fmu, tmp_path / "u")
    done = subprocess.run([str(host), str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, "1", "0.001"],
                          env={**MINIMAL_ENV, **env}, capture_output=True, text=True, timeout=60)
    assert done.returncode == 3, done.stderr  # the host's own exit code for a failed FMI call, not a crash
    assert "fmi2Instantiate returned NULL" in done.stderr
    assert "Fatal Python error" not in done.stderr
    return done.stderr


def _run_once(host: Path, fmu: Path, tmp_path: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    md = read_model_description(str(fmu))
    fmu_dir = _unzip(fmu, tmp_path / "run")
    return subprocess.run([str(host), str(fmu_dir), md.coSimulation.modelIdentifier, md.guid, "3", "0.001"],
                          env=env, capture_output=True, text=True, timeout=60)


def _broken_encodings(folder: Path) -> Path:
    """A folder holding an `encodings` package that cannot be imported (what kills Py_Initialize)."""
    (folder / "encodings").mkdir(parents=True)
    (folder / "encodings" / "__init__.py").write_text("raise ImportError('a broken encodings package')\n")
    return folder


@pytest.mark.parametrize("env", ["PYTHONPATH", "PYTHONHOME", "both", "env -i"])
def test_host_python_variables_are_ignored(host: Path, fmus: dict[str, Path], tmp_path: Path, env: str) -> None:
    """The interpreter starts from an isolated PyConfig: a broken `encodings` on the host's PYTHONPATH,
    a PYTHONHOME without Python, or no environment at all (fmusim-style `env -i`) change nothing."""
    broken = str(_broken_encodings(tmp_path / "pp"))
    empty = tmp_path / "no-python-here"
    empty.mkdir()
    envs = {"PYTHONPATH": {**MINIMAL_ENV, "PYTHONPATH": broken},
            "PYTHONHOME": {**MINIMAL_ENV, "PYTHONHOME": str(empty)},
            "both": {**MINIMAL_ENV, "PYTHONPATH": broken, "PYTHONHOME": str(empty), "PYTHONNOUSERSITE": "",
                     "PYTHONSTARTUP": broken + "/encodings/__init__.py"},
            "env -i": {}}
    done = _run_once(host, fmus["TdcController"], tmp_path, envs[env])
    assert done.returncode == 0, done.stderr
    rows = done.stdout.split()
    assert rows[0] == "time" and [float(t) for t in rows[1:]] == pytest.approx([0.0, 0.001, 0.002, 0.003])


def test_empty_home_is_an_fmi_error_not_a_crash(host: Path, fmus: dict[str, Path], tmp_path: Path) -> None:
    """PVI_PYTHONHOME (the one override) naming a folder without Python: NULL and a message saying what to do."""
    lib = shim.python_lib()
    assert lib is not None
    bad = tmp_path / "no-python-here"
    bad.mkdir()
    log = _instantiate_fails(host, fmus["TdcController"], tmp_path, {"PVI_PYTHONHOME": str(bad)})
    assert f"its home {bad} (from PVI_PYTHONHOME) has no standard library" in log
    assert f"{bad}/lib/python{lib.version}/os.py is missing" in log
    assert "Unset PVI_PYTHONHOME, or set it to the prefix of a Python" in log and str(lib.home) in log


def test_fake_home_is_an_fmi_error_not_a_crash(host: Path, fmus: dict[str, Path], tmp_path: Path) -> None:
    """A home that passes the shim's file checks but whose standard library is broken: Python's start-up
    fails in init_fs_encoding, which Py_Initialize turns into a fatal error; the shim reports the
    PyStatus and returns NULL, and the host lives on."""
    lib = shim.python_lib()
    assert lib is not None
    fake = tmp_path / "fake-home"
    stdlib = _broken_encodings(fake / "lib" / f"python{lib.version}")
    (stdlib / "os.py").write_text("# not the standard library\n")
    log = _instantiate_fails(host, fmus["TdcController"], tmp_path, {"PVI_PYTHONHOME": str(fake)})
    assert f"cannot start with home {fake} (from PVI_PYTHONHOME): Py_InitializeFromConfig failed" in log
    assert "init_fs_encoding" in log  # Python's own reason, from the PyStatus


def test_missing_libpython_is_an_fmi_error_not_a_crash(host: Path, tmp_path: Path) -> None:
    """A shim whose libpython is nowhere (as on a machine without the build's Python) says so and returns NULL."""
    lib = shim.python_lib()
    if shim.unavailable_reason() is not None or lib is None:
        pytest.skip(f"no C-host support here: {shim.unavailable_reason()}")
    gone = tmp_path / "gone"
    hidden = shim.PythonLib(soname="libpython-hidden.so.1.0", path=gone / "libpython-hidden.so.1.0", libdir=gone,
                            home=lib.home, executable=lib.executable, version=lib.version)
    fmu = tmp_path / "TdcController.fmu"
    script = build.FMU_SOURCES / build.BUILTIN["TdcController"] / "TdcController.py"
    build.build_script(script, fmu, build.source_files("TdcController")[1:])
    # rebuild the shim of this FMU around the hidden libpython: unpatch (layer back in place), patch again
    with zipfile.ZipFile(fmu) as z:
        entries = {i.filename: z.read(i.filename) for i in z.infolist()}
    layer = entries.pop("binaries/linux64/TdcController_python.so")
    entries["binaries/linux64/TdcController.so"] = layer
    with zipfile.ZipFile(fmu, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)
    assert shim.patch_fmu(fmu, hidden)
    log = _instantiate_fails(host, fmu, tmp_path, {})
    assert "cannot load the Python library it embeds: libpython-hidden.so.1.0" in log
    assert "install that Python (with its shared library libpython-hidden.so.1.0)" in log


def test_shim_compiles_with_awkward_home(tmp_path: Path) -> None:
    """Paths with quotes, backslashes and non-ASCII characters are baked in as valid C literals."""
    cc = shim.compiler()
    if cc is None or shim.python_lib() is None:
        pytest.skip("no C compiler or no shared libpython")
    lib = shim.python_lib()
    assert lib is not None
    odd = shim.PythonLib(soname=lib.soname, path=lib.path, libdir=lib.libdir, home=Path('/opt/py "é\\x"/3'))
    out = shim.build_shim(tmp_path / "pvishim.so", odd, cc)
    assert str(odd.home).encode() in out.read_bytes()


PROBE = '''
import json
import sys

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Probe(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 0.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        with open(OUT, "w") as f:
            json.dump({"path": sys.path, "executable": sys.executable, "prefix": sys.prefix}, f)

    def do_step(self, current_time, step_size):
        return True
'''


def test_c_host_runs_the_build_interpreter(host: Path, tmp_path: Path) -> None:
    """In a C host the embedded Python is the build's: home, stdlib and sys.executable, not PATH's python3."""
    lib = shim.python_lib()
    if shim.unavailable_reason() is not None or lib is None:
        pytest.skip(f"no C-host support here: {shim.unavailable_reason()}")
    out = tmp_path / "probe.json"
    script = tmp_path / "Probe.py"
    script.write_text(f"OUT = {str(out)!r}\n" + PROBE)
    fmu = build.build_script(script, tmp_path / "Probe.fmu")
    md = read_model_description(str(fmu))
    fmu_dir = _unzip(fmu, tmp_path / "u")
    done = subprocess.run([str(host), str(fmu_dir), "Probe", md.guid, "1", "0.001"], env=MINIMAL_ENV,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    seen = json.loads(out.read_text())
    assert seen["prefix"] == str(lib.home)
    assert seen["path"][0] == str(fmu_dir / "resources")
    assert all(p.startswith(str(lib.home)) for p in seen["path"][1:]), seen["path"]
    if lib.executable is not None:
        assert seen["executable"] == str(lib.executable)


@pytest.fixture(scope="module")
def native_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from pvi_cosim.toolchain import native

    if native.compiler() is None:
        pytest.skip("no C compiler for the native FMUs")
    return native.build_native(tmp_path_factory.mktemp("c_host_native"))


PLANT_NAMES = {"m_p": "mass", "V_valve": "u_valve_V", "acc_sensor": "acc_meas_V", "a_p": "acc_payload",
               "v_p": "vel_payload", "x_p": "z_payload", "P_chamber": "p_chamber", "mdot": "mdot_in", "m_gas": "m_air"}
TDC_NAMES = {"acc_sensor": "acc_meas_V", "V_valve": "u_valve_V", "v_est": "vel_est", "a_est": "acc_est"}


def _native_vs_python(host: Path, native_fmu: Path, python_fmu: Path, names: dict[str, str],
                      params: dict[str, float], inputs: list[str], values: np.ndarray, outputs: list[str],
                      tmp_path: Path) -> np.ndarray:
    """The native FMU in the C host against the Python FMU under fmpy: the same numbers."""
    md_n, md_p = read_model_description(str(native_fmu)), read_model_description(str(python_fmu))
    c_rows = _run_host(host, _unzip(native_fmu, tmp_path / "n"), md_n,
                       dict(zip(_vrs(md_n, [names[k] for k in params]), params.values(), strict=True)),
                       _vrs(md_n, [names[k] for k in inputs]), values, _vrs(md_n, [names[k] for k in outputs]),
                       tmp_path)
    py_rows = _run_fmpy(_unzip(python_fmu, tmp_path / "p"), md_p,
                        dict(zip(_vrs(md_p, list(params)), params.values(), strict=True)),
                        _vrs(md_p, inputs), values, _vrs(md_p, outputs))
    np.testing.assert_allclose(c_rows, py_rows, rtol=1e-12, atol=1e-300)
    return c_rows


def test_native_plant_in_c_host_matches_python_plant(host: Path, native_fmus: dict[str, Path], tmp_path: Path) -> None:
    outputs = ["acc_sensor", "a_p", "v_p", "x_p", "P_chamber", "mdot", "m_gas"]
    rows = _native_vs_python(host, native_fmus["NativePviPlant"], build.build_fmu("PviPlant", tmp_path / "b"),
                             PLANT_NAMES, {"m_p": 90.0}, ["V_valve"], np.ones((STEPS, 1)), outputs, tmp_path)
    assert rows[-1, 4] > 0.0


def test_native_tdc_in_c_host_matches_python_tdc(host: Path, native_fmus: dict[str, Path], tmp_path: Path) -> None:
    rows = _native_vs_python(host, native_fmus["NativeTdc"], build.build_fmu("TdcController", tmp_path / "b"),
                             TDC_NAMES, {}, ["acc_sensor"], _sensor_signal(), ["V_valve", "v_est", "a_est"], tmp_path)
    assert np.any(rows[:, 1] != 0.0)
