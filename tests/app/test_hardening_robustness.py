"""Issue #16, robustness classes: the number rule everywhere, depth and size bounds, damaged
archives, output errors (bad paths, full disks) and signals delivered at chosen points (the
PVI_COSIM_TEST_SIGNAL hook of pvi_cosim.core.interrupts). Each test crafts its own instance.
"""

from __future__ import annotations

import errno
import json
import os
import resource
import signal
import socket
import subprocess
import sys
import threading
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.core import atomic, interrupts
from pvi_cosim.core.errors import BadInput
from pvi_cosim.io.atomic import read_csv
from pvi_cosim.scenario.schema import load_yaml
from pvi_cosim.toolchain.build import builtin_path

ROOT = Path(__file__).resolve().parents[2]
HAMMER = yaml.safe_load((ROOT / "scenarios" / "hammer.yaml").read_text())
SHORT = ["--set", "experiment.stop=0.05", "--set", "disturbances.blow.times=[0.01]"]


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0] and "Warning" not in err[0]
    return err[0]


def write_scenario(tmp_path: Path, text: str | None = None, **changes: object) -> Path:
    doc = yaml.safe_load(yaml.safe_dump(HAMMER))
    doc["experiment"]["stop"] = 0.05
    doc["disturbances"]["blow"]["times"] = [0.01]
    doc["cases"] = {k: doc["cases"][k] for k in ("passive", "tdc")}
    doc.update(changes)
    path = tmp_path / "s.yaml"
    path.write_text(text if text is not None else yaml.safe_dump(doc))
    return path


def run(tmp_path: Path, path: Path, *extra: str) -> int:
    return main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots", *extra])


# -- one number rule ---------------------------------------------------------------------------


def test_yaml_12_float_spellings_are_floats(tmp_path):
    p = tmp_path / "n.yaml"
    p.write_text("a: 1.0e308\nb: 1e5\nc: .5e3\nd: -2E-3\ne: 12\nf: 1.2.3\ng: 1_000\n")
    doc = load_yaml(p)
    assert doc == {"a": 1.0e308, "b": 1e5, "c": 500.0, "d": -2e-3, "e": 12, "f": "1.2.3", "g": 1000}
    assert isinstance(doc["b"], float) and isinstance(doc["e"], int)


@pytest.mark.parametrize("key, text, expect", [
    ("components.controller.parameters.Mbar_p", "1e300", "beyond"),
    ("components.controller.parameters.Mbar_p", "1.0e308", "beyond"),
    ("experiment.stop", "1e308", "beyond"),
    ("experiment.step", "5e-324", "steps is more than"),
    ("disturbances.blow.times", "[1e308]", "beyond"),
    ("disturbances.blow.amplitude", ".inf", "finite"),
])
@pytest.mark.parametrize("how", ["yaml", "set"])
def test_number_rule_in_yaml_and_set(tmp_path, capsys, key, text, expect, how):
    if how == "set":
        path = write_scenario(tmp_path)
        rc = run(tmp_path, path, "--set", f"{key}={text}")
    else:
        raw = yaml.safe_dump(yaml.safe_load(write_scenario(tmp_path).read_text()))
        doc = yaml.safe_load(raw)
        node = doc
        parts = key.split(".")
        for part in parts[:-1]:
            node = node[part]
        node[parts[-1]] = "__X__"
        path = write_scenario(tmp_path, yaml.safe_dump(doc).replace("'__X__'", text).replace("__X__", text))
        rc = run(tmp_path, path)
    assert rc == 2
    line = one_error_line(capsys)
    assert key.split(".")[-1] in line and expect in line


@pytest.fixture(scope="module")
def ssp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ssp") / "hammer.ssp"
    assert main(["export-ssp", "scenarios/hammer.yaml", "--case", "tdc", *SHORT, "-o", str(out)]) == 0
    return out


def edit_ssp(src: Path, dst: Path, edit) -> Path:  # noqa: ANN001
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "SystemStructure.ssd":
                new = edit(data.decode())
                assert new != data.decode()
                data = new.encode()
            zout.writestr(info, data)
    return dst


@pytest.mark.parametrize("value, expect", [("1e300", "beyond"), ("1e400", "finite"), ("nan", "finite"),
                                           ("abc", "not a number")])
def test_number_rule_in_ssp_values(tmp_path, ssp, capsys, value, expect):
    def bad_mbar(ssd: str) -> str:
        i = ssd.index('name="controller.Mbar_p"') if 'name="controller.Mbar_p"' in ssd else ssd.index('name="Mbar_p"')
        j = ssd.index('value="', i) + len('value="')
        return ssd[:j] + value + ssd[ssd.index('"', j):]

    evil = edit_ssp(ssp, tmp_path / "v.ssp", bad_mbar)
    assert run(tmp_path, evil) == 2
    line = one_error_line(capsys)
    assert "Mbar_p" in line and expect in line and "boolean" not in line.lower()


def test_number_rule_in_csv_tables(tmp_path, capsys):
    rec = tmp_path / "r.csv"
    rec.write_text("t,a\n" + "".join(f"{i * 0.01},0\n" for i in range(5)) + "0.05,1e400\n")
    path = write_scenario(tmp_path, disturbances={"rec": {"kind": "csv", "path": str(rec)}})
    assert run(tmp_path, path) == 2
    assert "data row 6, column 1: must be a finite number" in one_error_line(capsys)


def test_numpy_warnings_never_precede_the_error_line(capsys, monkeypatch):
    import pvi_cosim.app.cli as cli

    def noisy(args):  # noqa: ANN001, ANN202
        np.array([1e308]) * 10.0  # overflow: would print a RuntimeWarning
        np.log(np.array([0.0]))
        raise BadInput("f.yaml: key: problem")

    monkeypatch.setattr(cli, "_cmd_run", noisy)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning would fail the command instead of passing silently
        assert main(["run", "x.yaml"]) == 2
    assert one_error_line(capsys) == "pvi-cosim: error: f.yaml: key: problem"


# -- depth and size bounds, fast and with the right reason ---------------------------------------


def test_deep_set_path_is_refused(tmp_path, capsys):
    t0 = time.perf_counter()
    assert run(tmp_path, write_scenario(tmp_path), "--set", ".".join(["a"] * 1200) + "=1") == 2
    assert "levels deep" in one_error_line(capsys)
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize("depth", [100, 20000])
def test_deep_set_value_is_refused(tmp_path, capsys, depth):
    assert run(tmp_path, write_scenario(tmp_path), "--set", "description=" + "[" * depth + "]" * depth) == 2
    assert "deeper than 64" in one_error_line(capsys)


def test_deep_ssp_annotation_is_refused(tmp_path, ssp, capsys):
    evil = edit_ssp(ssp, tmp_path / "deep.ssp",
                    lambda ssd: ssd.replace(">name: hammer\n", ">name: hammer\nx: " + "[" * 20000 + "]" * 20000 + "\n"))
    assert run(tmp_path, evil) == 2
    line = one_error_line(capsys)
    assert "Annotation" in line and ("deeper than 64" in line or "nests" in line)


def test_long_csv_field_is_refused(tmp_path, capsys):
    rec = tmp_path / "r.csv"
    rec.write_text("t,a\n0," + "9" * (200 << 10) + "\n")
    path = write_scenario(tmp_path, disturbances={"rec": {"kind": "csv", "path": str(rec)}})
    assert run(tmp_path, path) == 2
    line = one_error_line(capsys)
    assert "line 2: not a CSV row" in line and "9999" not in line


@pytest.mark.parametrize("size, reason", [(5_000_000, "larger than a scenario may be"),
                                          (900_000, "values, more than")])
def test_big_file_of_numbers_is_refused_fast(tmp_path, capsys, size, reason):
    path = tmp_path / "big.yaml"
    line = ", ".join(["1.5"] * 20)
    path.write_text(("- [" + line + "]\n") * (size // (len(line) + 5)))
    t0 = time.perf_counter()
    assert run(tmp_path, path) == 2
    assert time.perf_counter() - t0 < 2.0
    assert reason in one_error_line(capsys)


# -- damaged archives, refused at load time --------------------------------------------------------


def copy_fmu(dst: Path, edit=None, extra: dict[str, bytes] | None = None) -> Path:  # noqa: ANN001
    with zipfile.ZipFile(builtin_path("PviPlant")) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            zout.writestr(info, zin.read(info))
        for name, data in (extra or {}).items():
            zout.writestr(zipfile.ZipInfo(name), data)
    return dst


def corrupt_crc(path: Path, member: str) -> None:
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo(member)
    data = bytearray(path.read_bytes())
    # The first byte of the member's data (stored after its local header): changes the CRC.
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def plant_scenario(tmp_path: Path, fmu: Path) -> Path:
    doc = yaml.safe_load(write_scenario(tmp_path).read_text())
    doc["components"]["plant"]["fmu"] = str(fmu)
    return write_scenario(tmp_path, yaml.safe_dump(doc))


def test_bad_crc_is_refused_at_load(tmp_path, capsys):
    fmu = copy_fmu(tmp_path / "Crc.fmu", extra={"resources/big.txt": b"abcdefgh" * 4000})
    corrupt_crc(fmu, "resources/big.txt")
    assert run(tmp_path, plant_scenario(tmp_path, fmu)) == 2
    line = one_error_line(capsys)
    assert "components.plant.fmu" in line and "resources/big.txt" in line and "damaged" in line
    assert not (tmp_path / "out").exists()


def test_absolute_member_is_refused_at_load(tmp_path, capsys):
    fmu = copy_fmu(tmp_path / "Abs.fmu", extra={"/tmp/pvi-evil.txt": b"x"})
    assert run(tmp_path, plant_scenario(tmp_path, fmu)) == 2
    assert "absolute path" in one_error_line(capsys)
    assert not (tmp_path / "out").exists()  # no header-only CSV


def test_non_numeric_step_size_is_refused(tmp_path, ssp, capsys):
    evil = edit_ssp(ssp, tmp_path / "s.ssp", lambda ssd: ssd.replace('stepSize="0.001"', 'stepSize="fast"'))
    assert run(tmp_path, evil) == 2
    assert "stepSize: not a number" in one_error_line(capsys)


# -- output errors: bad path (2) or full disk (1), one line, nothing left ----------------------------


def _full_disk(fh):  # noqa: ANN001, ANN202
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("command", ["export-ssp", "export-fmu"])
@pytest.mark.parametrize("fault", ["full", "file-as-folder", "existing-folder", "read-only"])
def test_export_output_errors(tmp_path, capsys, monkeypatch, command, fault):
    target = tmp_path / "x.out"
    if fault == "read-only":
        # sysfs refuses new files even to root: a read-only place without mounting anything.
        target = Path("/sys/pvi-cosim-test.out")
        if not Path("/sys").is_dir() or os.path.exists(target):
            pytest.skip("no sysfs at /sys")
    if fault == "full":
        monkeypatch.setattr(atomic, "_fault_hook", _full_disk)
    elif fault == "file-as-folder":
        (tmp_path / "file").write_text("")
        target = tmp_path / "file" / "x.out"
    elif fault == "existing-folder":
        target.mkdir()
    rc = main([command, "scenarios/hammer.yaml", "--case", "tdc", *SHORT, "-o", str(target)])
    assert rc == (1 if fault == "full" else 2)
    line = one_error_line(capsys)
    assert str(target) in line
    assert sorted(p.name for p in tmp_path.rglob("*")) == {"full": [], "file-as-folder": ["file"],
                                                            "existing-folder": ["x.out"], "read-only": []}[fault]
    assert not os.path.exists("/sys/pvi-cosim-test.out")


def test_disk_full_through_rlimit_fsize(tmp_path):
    # A real short write: the file size limit makes write() fail with EFBIG part-way through the SSP.
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 << 10, 64 << 10))

    out = tmp_path / "x.ssp"
    p = subprocess.run([sys.executable, "-m", "pvi_cosim", "export-ssp", "scenarios/hammer.yaml", "--case", "tdc",
                        "-o", str(out)], cwd=ROOT, capture_output=True, text=True, preexec_fn=limit, timeout=120)
    assert p.returncode == 1, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0] and "cannot write results" in lines[0]
    assert list(tmp_path.iterdir()) == []


def test_figure_that_fails_to_write_leaves_no_truncated_png(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "response.png").write_bytes(b"old figure")

    def hook(fh):  # noqa: ANN001, ANN202
        if os.path.basename(os.readlink(f"/proc/self/fd/{fh.fileno()}")).startswith(".response.png"):
            _full_disk(fh)

    monkeypatch.setattr(atomic, "_fault_hook", hook)
    assert main(["run", str(write_scenario(tmp_path)), "--out", str(out), "--quiet"]) == 1
    assert "response.png: cannot write results" in one_error_line(capsys)
    # The earlier run's figure went to previous/ before the run (a folder holds one run), whole; the
    # failed write left no truncated response.png in its place.
    assert (out / "previous" / "response.png").read_bytes() == b"old figure"
    assert not (out / "response.png").exists()
    assert not list(out.glob(".*"))
    assert {"passive.csv", "tdc.csv", "metrics.json"} <= {p.name for p in out.iterdir()}


def test_sweep_out_errors(tmp_path, capsys):
    sweep = tmp_path / "sw.yaml"
    sweep.write_text(yaml.safe_dump({"name": "sw", "scenario": str(write_scenario(tmp_path)), "case": "tdc",
                                     "grid": {"controller.Mbar_p": [0.04]}}))
    (tmp_path / "file").write_text("")
    for out in (tmp_path / "file", tmp_path / "file" / "sub", Path("/sys/pvi-cosim-test")):  # /sys: read-only
        assert main(["sweep", str(sweep), "--out", str(out), "--quiet", "--no-plots", "--workers", "1"]) == 2
        assert str(out) in one_error_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "s.yaml", "sw.yaml"]


def test_sweep_on_a_full_disk_ends_in_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(atomic, "_fault_hook", _full_disk)
    sweep = tmp_path / "sw.yaml"
    sweep.write_text(yaml.safe_dump({"name": "sw", "scenario": str(write_scenario(tmp_path)), "case": "tdc",
                                     "grid": {"controller.Mbar_p": [0.04]}}))
    out = tmp_path / "o"
    assert main(["sweep", str(sweep), "--out", str(out), "--quiet", "--no-plots", "--workers", "1"]) == 1
    line = one_error_line(capsys)
    assert "No space left on device" in line and str(out) in line
    assert not [p for p in out.rglob("*") if p.is_file()]  # no point file, no table, no temporary


# -- --scheduler that accepts and never answers ---------------------------------------------------


def test_scheduler_that_never_answers_times_out(tmp_path, capsys):
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    held: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                held.append(server.accept()[0])  # accepted, never answered
            except TimeoutError:
                pass

    threading.Thread(target=accept, daemon=True).start()
    sweep = tmp_path / "sw.yaml"
    sweep.write_text(yaml.safe_dump({"name": "sw", "scenario": str(write_scenario(tmp_path)), "case": "tdc",
                                     "grid": {"controller.Mbar_p": [0.04]}}))
    t0 = time.perf_counter()
    try:
        rc = main(["sweep", str(sweep), "--out", str(tmp_path / "o"), "--quiet", "--no-plots",
                   "--scheduler", f"tcp://127.0.0.1:{server.getsockname()[1]}", "--connect-timeout", "1"])
    finally:
        stop.set()
    assert rc == 2
    assert time.perf_counter() - t0 < 15
    line = one_error_line(capsys)
    assert "--scheduler" in line and "within 1 s" in line or "cannot connect" in line


# -- signals at chosen points -----------------------------------------------------------------------


def _default_signals() -> None:
    # A test run started in the background by a shell without job control inherits an ignored
    # SIGINT, which the child would keep (Python installs its handler only over the default).
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def signalled_run(tmp_path: Path, hook: str, *cases: str) -> tuple[subprocess.CompletedProcess, Path]:
    out = tmp_path / "out"
    private = tmp_path / "tmp"
    private.mkdir()
    env = {**os.environ, "PVI_COSIM_TEST_SIGNAL": hook, "TMPDIR": str(private)}
    args = [a for c in cases for a in ("--case", c)]
    p = subprocess.run([sys.executable, "-m", "pvi_cosim", "run", str(write_scenario(tmp_path)), "--out", str(out),
                        "--quiet", *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
                       preexec_fn=_default_signals)
    assert not list(private.iterdir()), "temporary folders left"
    assert not list(out.glob(".*")) if out.exists() else True, "temporary files left"
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    return p, out


def complete(out: Path, case: str) -> None:
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["cases"][case]["partial"] is False and doc["cases"][case]["rows"] == 51
    assert len(read_csv(out / f"{case}.csv")["time"]) == 51


@pytest.mark.parametrize("hook", ["case-end:SIGINT", "case-end:SIGINT:2", "case-end:SIGTERM",
                                  "case-written:SIGINT", "write:SIGINT:2", "write:SIGTERM"])
def test_signal_between_stepping_and_files_keeps_the_case(tmp_path, hook):
    p, out = signalled_run(tmp_path, hook)
    assert p.returncode == 130, p.stderr
    assert p.stderr.startswith("pvi-cosim: interrupted")
    complete(out, "passive")  # the case in hand is written whole; the next is not started
    assert not (out / "tdc.csv").exists()
    assert not (out / "response.png").exists()  # no figures after an interruption


def test_signal_after_the_last_case_is_not_swallowed(tmp_path):
    p, out = signalled_run(tmp_path, "case-end:SIGINT", "tdc")
    assert p.returncode == 130, p.stderr
    complete(out, "tdc")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_signal_during_set_up(tmp_path, sig):
    p, out = signalled_run(tmp_path, f"setup:{sig}")
    assert p.returncode == 130, p.stderr
    assert p.stderr.strip() == "pvi-cosim: interrupted" + ("" if sig == "SIGINT" else " by SIGTERM")
    assert not out.exists() or not list(out.iterdir())


def test_write_region_holds_a_signal_until_the_file_is_whole(tmp_path, monkeypatch):
    monkeypatch.setattr(interrupts, "_test_hook", "write:SIGINT")
    with interrupts.installed(), pytest.raises(KeyboardInterrupt):
        atomic.write_text(tmp_path / "a.txt", "whole\n")
    assert (tmp_path / "a.txt").read_text() == "whole\n"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]


@pytest.mark.parametrize("hook, rc, line", [
    ("imports:SIGTERM", 130, "pvi-cosim: interrupted by SIGTERM"),  # before numpy, fmpy, dask are imported
    ("imports:SIGINT:2", 130, "pvi-cosim: interrupted"),
    ("exit:SIGTERM:2", 0, None),  # after the exit code is chosen: ignored, not a kill with 143
])
def test_signal_before_and_after_the_command(tmp_path, hook, rc, line):
    env = {**os.environ, "PVI_COSIM_TEST_SIGNAL": hook}
    p = subprocess.run([sys.executable, "-m", "pvi_cosim", "build"], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120, preexec_fn=_default_signals)
    assert p.returncode == rc, p.stderr
    assert p.stderr.strip() == (line or "")
