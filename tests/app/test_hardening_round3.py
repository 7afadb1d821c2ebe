"""Issue #25 (hardening round 3), every class but the sweep's: each test crafts its own instance
(a C FMU that exits, crashes, hangs or changes directory on request, model descriptions and tables
that used to end in a traceback or be misread, outputs that are links, devices or inputs) and checks
the one mechanism that handles it (docs/reliability.md lists them).
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import yaml

from pvi_cosim.app.cli import main
from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.results import RunResult
from pvi_cosim.io import atomic
from pvi_cosim.signals import measurements, tables

ROOT = Path(__file__).resolve().parents[2]


def one_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


def cli(*args: str, cwd: Path | None = None, env: dict[str, str] | None = None,
        timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pvi_cosim", *args], cwd=cwd or ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})},
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.fixture(scope="module")
def misbehave(c_fmus: dict[str, Path]) -> Path:
    return c_fmus["Misbehave2"]


def rewrite_fmu(src: Path, dst: Path, edit=None, extra: list[tuple[str, bytes]] = ()) -> Path:  # noqa: ANN001
    """A copy of the FMU `src` with its model description edited (and members added)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml" and edit is not None:
                data = edit(data.decode()).encode()
            zout.writestr(item.filename, data)
        for name, data in extra:
            zout.writestr(name, data)
    return dst


# -- outputs: links refused, devices written through, `-o -`, inputs protected ----------------------


def test_symlink_given_as_output_is_neither_replaced_nor_followed(tmp_path, c_fmus, capsys):
    victim = tmp_path / "victim.csv"
    victim.write_text("precious")
    link = tmp_path / "out.csv"
    link.symlink_to(victim)
    assert main(["simulate", str(c_fmus["Counter2"]), "-o", str(link), "--quiet"]) == 2
    line = one_error_line(capsys)
    assert str(link) in line and "symbolic link" in line and "-o -" in line
    assert link.is_symlink() and victim.read_text() == "precious"


def test_character_device_is_written_through_in_place(c_fmus, capsys):
    assert main(["simulate", str(c_fmus["Counter2"]), "-o", "/dev/null", "--quiet"]) == 0
    assert Path("/dev/null").is_char_device()


def test_dash_writes_the_csv_to_standard_output(c_fmus, capsys):
    assert main(["simulate", str(c_fmus["Counter2"]), "-o", "-"]) == 0
    out, err = capsys.readouterr()
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == ["time", "count"] and len(rows) == 12  # DefaultExperiment 0..1 by 0.1
    assert [int(r[1]) for r in rows[1:]] == list(range(11))
    assert "-> standard output" in err
    assert not Path("-").exists()


def test_output_that_is_an_input_is_refused(tmp_path, c_fmus, capsys):
    fmu = tmp_path / "Counter2.fmu"
    fmu.write_bytes(c_fmus["Counter2"].read_bytes())
    before = fmu.read_bytes()
    assert main(["simulate", str(fmu), "-o", str(tmp_path / "." / "Counter2.fmu"), "--quiet"]) == 2
    assert "is the input" in one_error_line(capsys)
    table = tmp_path / "in.csv"
    table.write_text("time,real_in\n0,1\n1,2\n")
    fmu_in = c_fmus["Feedthrough2"]
    assert main(["simulate", str(fmu_in), "--input-file", str(table), "-o", str(table), "--quiet"]) == 2
    assert "is the input" in one_error_line(capsys)
    assert fmu.read_bytes() == before and table.read_text() == "time,real_in\n0,1\n1,2\n"


def test_two_runs_into_one_out_folder_are_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    with atomic.OutputLock(out):  # what the first run holds while it writes
        rc = main(["run", "scenarios/hammer.yaml", "--case", "tdc", "--set", "experiment.stop=0.01",
                   "--out", str(out), "--quiet", "--no-plots"])
    assert rc == 2
    assert "another pvi-cosim run is writing there" in one_error_line(capsys)
    assert not list(out.iterdir())  # nothing written, no lock file either


def test_csv_header_quoted_per_rfc_4180_and_formulas_defused(tmp_path):
    names = ["a,b", 'say "hi"', "line\nbreak", "=HYPERLINK(1)", "+1", "-x", "@sum", "'quoted", "plain"]
    result = RunResult(time=np.array([0.0, 1.0]), columns={n: np.array([1.0, 2.0]) for n in names})
    path = atomic.write_csv(tmp_path / "r.csv", result)
    with open(path, newline="") as fh:
        header = next(csv.reader(fh))
    assert header[0] == "time" and header[1:4] == names[:3]  # quoting keeps them one field each
    for field in header[4:9]:
        assert field.startswith("'"), field  # a spreadsheet shows it as text, never runs it
    assert ",plain\n0," in path.read_text()  # the header ends where it should, whatever its names hold
    back = atomic.read_csv(path)
    assert list(back) == ["time", *names]
    np.testing.assert_array_equal(back["plain"], [1.0, 2.0])


# -- working directory -----------------------------------------------------------------------------


def test_failed_fmu_load_leaves_the_working_directory_alone(tmp_path, c_fmus, capsys, monkeypatch):
    # A binary that is not a shared library: fmpy changes into binaries/linux64, fails, stays there.
    broken = tmp_path / "Broken.fmu"
    with zipfile.ZipFile(c_fmus["Counter2"]) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            zout.writestr(item.filename, b"not an ELF file" if item.filename.endswith(".so") else data)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["simulate", str(broken), "-o", "rel.csv", "--quiet"]) == 2
    assert os.getcwd() == str(work)
    line = one_error_line(capsys)
    assert "cannot instantiate" in line and "KeyError" not in line


def test_fmu_that_calls_chdir_does_not_move_the_results(tmp_path, misbehave):
    p = cli("simulate", str(misbehave), "--set", "mode=4", "--set", "at=2", "-o", "rel.csv", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert len((tmp_path / "rel.csv").read_text().splitlines()) == 12
    assert str(tmp_path / "rel.csv") in p.stdout  # the folder printed is the folder written


# -- in-process crash safety -------------------------------------------------------------------------


def test_rows_are_on_disk_as_they_come_even_after_kill_9(tmp_path, misbehave):
    p = cli("simulate", str(misbehave), "--set", "mode=7", "--set", "at=3", "-o", "out.csv", cwd=tmp_path)
    assert p.returncode == -signal.SIGKILL
    rows = np.load(tmp_path / "out.partial.npy")
    doc = json.loads((tmp_path / "out.partial.json").read_text())
    y = rows[:, doc["columns"]["Misbehave2.y"]]
    # the FMU killed itself inside step 3 (t 0.3 -> 0.4): rows 0..3 are there, the rest never came
    np.testing.assert_allclose(y[:4], [0.0, 0.1, 0.2, 0.3], rtol=0, atol=1e-15)
    assert np.isnan(y[4:]).all() and len(y) == 11


@pytest.mark.parametrize("mode, rc", [(2, -signal.SIGSEGV), (6, -signal.SIGABRT)])
def test_crash_in_terminate_or_free_keeps_every_row(tmp_path, misbehave, mode, rc):
    p = cli("simulate", str(misbehave), "--set", f"mode={mode}", "-o", "out.csv", cwd=tmp_path)
    assert p.returncode == rc, p.stderr
    lines = (tmp_path / "out.csv").read_text().splitlines()
    assert lines[0] == "time,y" and len(lines) == 12
    assert float(lines[-1].split(",")[1]) == pytest.approx(1.0, abs=1e-12)


def test_exit_0_inside_an_fmu_is_not_a_success(tmp_path, misbehave):
    p = cli("simulate", str(misbehave), "--set", "mode=1", "--set", "at=4", "-o", "out.csv", cwd=tmp_path)
    assert p.returncode == 1, (p.returncode, p.stderr)
    assert p.stderr.strip().splitlines() == [p.stderr.strip()] and "called exit()" in p.stderr
    rows = np.load(tmp_path / "out.partial.npy")
    assert np.isfinite(rows[:5, 0]).all() and np.isnan(rows[5:, 0]).all()


def scenario(tmp: Path, fmu: Path, **params: object) -> Path:
    doc = {"name": "mis", "components": {"m": {"fmu": str(fmu), "parameters": dict(params)}},
           "experiment": {"stop": 1.0, "step": 0.1, "step_timeout": 2},
           "record": {"variables": ["m.y"]}, "cases": {"one": {}}}
    path = tmp / "mis.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_hang_in_terminate_after_the_last_row_is_not_a_failed_step(tmp_path, misbehave):
    out = tmp_path / "out"
    p = cli("run", str(scenario(tmp_path, misbehave, mode=3)), "--out", str(out), "--quiet", "--no-plots")
    assert p.returncode == 1
    line = p.stderr.strip()
    assert "m: fmi2Terminate did not return" in line and "after the last row" in line, line
    assert "fmi2DoStep" not in line
    case = json.loads((out / "metrics.json").read_text())["cases"]["one"]
    assert case["partial"] is False and case["rows"] == 11 and case.get("status", "ok") == "ok", case
    assert len((out / "one.csv").read_text().splitlines()) == 12


def test_ansi_escapes_from_fmu_logs_never_reach_the_terminal(tmp_path, misbehave):
    p = cli("simulate", str(misbehave), "--set", "mode=5", "--set", "at=1", "--fmu-log", "-o", "o.csv",
            cwd=tmp_path)
    assert p.returncode == 1
    assert "\x1b" not in p.stderr and "\x07" not in p.stderr
    assert "red alert" in p.stderr


@pytest.mark.parametrize("sig", ["SIGHUP", "SIGUSR1"])
def test_sighup_and_sigusr1_end_a_run_like_sigterm(tmp_path, sig):
    out = tmp_path / "out"
    private = tmp_path / "tmp"
    private.mkdir()
    p = cli("run", "scenarios/hammer.yaml", "--set", "experiment.stop=0.05", "--set", "disturbances.blow.times=[0.01]",
            "--case", "passive", "--case", "tdc", "--out", str(out), "--quiet",
            env={"PVI_COSIM_TEST_SIGNAL": f"case-end:{sig}", "TMPDIR": str(private)}, timeout=300)
    assert p.returncode == 130, p.stderr
    assert p.stderr.strip() == f"pvi-cosim: interrupted by {sig}" or p.stderr.startswith("pvi-cosim: interrupted")
    assert sig in p.stderr
    doc = json.loads((out / "metrics.json").read_text())
    assert list(doc["cases"]) == ["passive"] and doc["cases"]["passive"]["partial"] is False
    assert not list(private.iterdir()) and not list(out.glob("*.partial.*"))


# -- model descriptions and FMUs that used to end in a traceback -------------------------------------


MD_EDITS = {
    "tolerance": (lambda x: x.replace('stepSize="0.1"', 'stepSize="0.1" tolerance="abc"'), "tolerance='abc'"),
    "fmi1": (lambda x: x.replace('fmiVersion="2.0"', 'fmiVersion="1.0"'), "fmiVersion='1.0'"),
    "no-variables": (lambda x: x[:x.index("<ModelVariables>")] + x[x.index("</ModelVariables>") + 17:],
                     "no <ModelVariables>"),
    "bad-index": (lambda x: x.replace('<Unknown index="1"/>', '<Unknown index="7"/>'), "index='7'"),
    "duplicate-name": (lambda x: x.replace('name="increment"', 'name="count"'), "'count' is declared twice"),
    "wrong-guid": (lambda x: x.replace("counter2-1}", "counter2-X}"), "cannot instantiate"),
}


@pytest.mark.parametrize("case", sorted(MD_EDITS))
def test_broken_model_description_is_one_line_exit_2(tmp_path, c_fmus, capsys, case):
    edit, expected = MD_EDITS[case]
    fmu = rewrite_fmu(c_fmus["Counter2"], tmp_path / "X.fmu", edit)
    assert main(["simulate", str(fmu), "-o", str(tmp_path / "o.csv"), "--quiet"]) == 2
    line = one_error_line(capsys)
    assert str(fmu) in line and expected in line, line


def test_enumeration_item_that_is_not_an_integer(tmp_path, c_fmus, capsys):
    def edit(x: str) -> str:
        types = ('<TypeDefinitions><SimpleType name="E"><Enumeration><Item name="a" value="abc"/>'
                 '</Enumeration></SimpleType></TypeDefinitions>')
        return x.replace("<LogCategories>", types + "<LogCategories>")
    fmu = rewrite_fmu(c_fmus["Counter2"], tmp_path / "E.fmu", edit)
    # the type must be used by a variable for fmpy to attach it
    fmu = rewrite_fmu(fmu, tmp_path / "E2.fmu", lambda x: x.replace(
        '<Integer start="1"/>', '<Enumeration declaredType="E" start="1"/>'))
    assert main(["simulate", str(fmu), "--quiet", "-o", str(tmp_path / "o.csv")]) == 2
    line = one_error_line(capsys)
    assert "Enumeration 'E'" in line and "value='abc'" in line


def test_duplicate_model_description_member_is_refused(tmp_path, c_fmus, capsys):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate name we write on purpose
        fmu = rewrite_fmu(c_fmus["Counter2"], tmp_path / "D.fmu", extra=[("modelDescription.xml", b"<x/>")])
    assert main(["simulate", str(fmu), "--quiet", "-o", str(tmp_path / "o.csv")]) == 2
    assert "'modelDescription.xml' appears twice" in one_error_line(capsys)


# -- tables: every column that cannot be used is an error naming file and column --------------------


@pytest.mark.parametrize("variables, column, problem", [
    ({"time": np.arange(3.0), "u": np.array([1 + 2j, 2, 3])}, "u", "complex"),
    ({"time": np.array([0, 1, 2]) * (1 + 1j), "u": np.arange(3.0)}, "time", "complex"),
    ({"time": "0 1 2", "u": np.arange(3.0)}, "time", "not a numeric vector"),
    ({"time": np.ones((3, 2)), "u": np.arange(3.0)}, "time", "3x2 matrix"),
    ({"time": np.arange(3.0), "u": np.array(["a", "b", "c"])}, "u", "text"),
    ({"data": np.ones((3, 3)), "names": np.array(["time", "u", "u"], dtype=object)}, "u", "appears twice"),
])
def test_mat_columns_that_cannot_be_used(tmp_path, variables, column, problem):
    path = tmp_path / "t.mat"
    scipy.io.savemat(str(path), variables)
    with pytest.raises(BadInput) as err:
        tables.load_table(path, ["u"])
    assert f"{path}: column '{column}'" in str(err.value) and problem in str(err.value), str(err.value)


def test_mat_cell_time_is_refused(tmp_path):
    path = tmp_path / "t.mat"
    scipy.io.savemat(str(path), {"time": np.array([[1.0], "x"], dtype=object), "u": np.arange(2.0)})
    with pytest.raises(BadInput, match=r"column 'time': a MAT cell variable"):
        tables.load_table(path, ["u"])


def test_time_units_are_converted_or_refused(tmp_path):
    ms = tmp_path / "ms.csv"
    ms.write_text("time [ms],u\n0,1\n500,2\n1000,3\n")
    t = tables.load_table(ms, ["u"])
    np.testing.assert_array_equal(t.time, [0.0, 0.5, 1.0])
    kg = tmp_path / "kg.csv"
    kg.write_text("time [kg],u\n0,1\n1,2\n")
    with pytest.raises(BadInput, match=r"kg.csv: column 'time': 'kg' is not a unit of time"):
        tables.load_table(kg, ["u"])


def test_csv_quoted_field_with_a_line_break(tmp_path):
    path = tmp_path / "q.csv"
    path.write_text('time,u\n0,"1\n2"\n1,3\n')
    with pytest.raises(BadInput, match=r"q.csv: row 2: a quoted field runs over the end of the line"):
        tables.load_table(path, ["u"])


def test_parquet_unit_metadata_that_is_not_utf8(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = pa.schema([pa.field("time", pa.float64()), pa.field("u", pa.float64(), metadata={b"unit": b"\xff\xfe"})])
    path = tmp_path / "p.parquet"
    pq.write_table(pa.table({"time": [0.0, 1.0], "u": [1.0, 2.0]}, schema=schema), str(path))
    with pytest.raises(BadInput, match=r"p.parquet: u: its 'unit' metadata is not UTF-8"):
        measurements.load_parquet(path, ["u"])


# -- compression bombs: sizes from the headers, before anything is inflated -------------------------


def test_mat_bomb_refused_from_its_headers(tmp_path, monkeypatch):
    path = tmp_path / "bomb.mat"
    scipy.io.savemat(str(path), {"time": np.arange(2.0), "u": np.zeros(300_000)}, do_compression=True)
    assert path.stat().st_size < 20_000  # 2.4 MB of zeros in a few kB
    monkeypatch.setattr(tables, "MAX_MAT_BYTES", 1 << 20)
    monkeypatch.setattr(scipy.io, "loadmat", lambda *a, **k: pytest.fail("inflated before the check"))
    with pytest.raises(BadInput, match=r"bomb.mat: its variables declare more than 1 MiB.*'u', 1x300000 double"):
        tables.load_table(path, ["u"])


def test_parquet_bomb_refused_from_its_metadata(tmp_path, monkeypatch):
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = tmp_path / "bomb.parquet"
    n = 200_000
    pq.write_table(pa.table({"time": np.arange(n, dtype=float), "u": np.zeros(n)}), str(path), compression="zstd")
    monkeypatch.setattr(measurements, "MAX_DECODED_BYTES", 1 << 20)
    monkeypatch.setattr(pq, "read_table", lambda *a, **k: pytest.fail("decoded before the check"))
    with pytest.raises(BadInput, match=r"bomb.parquet: declares 200000 rows"):
        measurements.load_parquet(path, ["u"])


def test_mf4_bomb_refused_from_its_channel_group(tmp_path, monkeypatch):
    from asammdf import MDF, Signal

    path = tmp_path / "bomb.mf4"
    n = 100_000
    mdf = MDF(version="4.10")
    mdf.append([Signal(np.zeros(n), np.arange(n, dtype=float), name="u")])
    mdf.save(str(path), compression=2)
    mdf.close()
    monkeypatch.setattr(measurements, "MAX_DECODED_BYTES", 1 << 20)
    with pytest.raises(BadInput, match=r"bomb.mf4: u: the channels asked for declare more than 1 MiB"):
        measurements.load_mf4(path, ["u"])


def test_csv_reader_memory_is_about_8_bytes_a_value(tmp_path):
    import tracemalloc

    n = 200_000
    path = tmp_path / "big.csv"
    t = np.arange(n) * 1e-3
    np.savetxt(path, np.column_stack([t, np.sin(t), np.cos(t), t * 2]), delimiter=",", fmt="%.6f",
               header="time,a,b,c", comments="")
    tracemalloc.start()
    try:
        table = tables.load_table(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    kept = n * 4 * 8 + n * 8  # the values and the row numbers
    # one chunk of text as Python strings (65 536 rows x 4 cells of ~60 B) on top of what is kept;
    # the whole file as strings (the former reader) was ~60 MB here
    assert peak < kept + 40e6, peak
    assert len(table.time) == n and table.columns["a"][-1] == pytest.approx(np.sin(t[-1]), abs=1e-6)


# -- quadratic costs -----------------------------------------------------------------------------------


def test_snap_is_logarithmic_in_near_equal_stamps(monkeypatch):
    calls = [0]
    real_abs = np.abs

    def counting_abs(x):  # noqa: ANN001, ANN202
        calls[0] += 1
        return real_abs(x)

    n = 200_000
    time = 1.0 + np.arange(n) * 1e-15  # every stamp within isclose of 1.0
    t = np.array([1.0, 0.5, 2.0])
    below = np.searchsorted(time, t, side="right") - 1
    monkeypatch.setattr(tables.np, "abs", counting_abs)
    got = tables._snap(time, t, below)
    monkeypatch.setattr(tables.np, "abs", real_abs)
    assert calls[0] <= 3 * 20  # log2(200 000) < 18 passes, a few abs each (a walk took 200 000)
    # the reference: advance one sample at a time while the next is within isclose
    import math
    want = []
    for ti, b in zip(t, below, strict=True):
        j = int(b)
        while j + 1 < n and math.isclose(time[j + 1], ti, rel_tol=1e-9):
            j += 1
        want.append(j)
    assert got.tolist() == want


def test_port_names_are_linear_in_the_recorded_outputs():
    from types import SimpleNamespace

    from pvi_cosim.core.system import VarRef
    from pvi_cosim.cosim.plan import port_names

    compared = [0]

    class Name(str):  # counts the comparisons a lookup makes (a list's `in` compares with every entry)
        __hash__ = str.__hash__

        def __eq__(self, other: object) -> bool:
            compared[0] += 1
            return str.__eq__(self, other)

    n = 3000
    refs = [VarRef("c", Name(f"y{i}")) for i in range(n)] + [VarRef("c", Name("y0"))]
    checked = SimpleNamespace(connections=[], inputs={}, record=refs, limits={})
    _, out = port_names(checked, ["c"])
    assert out["c"][:2] == ["y0", "y1"] and len(out["c"]) == n  # first-use order, each once
    assert compared[0] <= 2 * n, compared[0]  # a list's `in` made n * n / 2 = 4.5 million


# -- YAML 1.1's base 60, duplicate SSV parameters -------------------------------------------------------


def test_sexagesimal_is_text_not_ninety_seconds(capsys):
    from pvi_cosim.scenario.schema import apply_overrides, parse_value

    assert parse_value("1:30") == "1:30" and parse_value("190:20:30.5") == "190:20:30.5"
    assert parse_value("90") == 90 and parse_value("1e3") == 1000.0
    doc = apply_overrides({"experiment": {"stop": 1.0}}, ["experiment.stop=1:30"], "s.yaml")
    assert doc["experiment"]["stop"] == "1:30"
    assert main(["run", "scenarios/hammer.yaml", "--set", "experiment.stop=1:30", "--quiet", "--no-plots",
                 "--out", "/nonexistent/never"]) == 2
    assert "experiment.stop" in one_error_line(capsys)


def test_duplicate_ssv_parameter_is_refused(tmp_path, capsys):
    ssp = tmp_path / "h.ssp"
    assert main(["export-ssp", "scenarios/hammer.yaml", "--case", "tdc", "--set", "experiment.stop=0.05",
                 "-o", str(ssp)]) == 0
    capsys.readouterr()
    dup = tmp_path / "dup.ssp"
    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(dup, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith(".ssv") or item.filename == "SystemStructure.ssd":
                text = data.decode()
                start = text.find("<ssv:Parameter ")
                if start >= 0:
                    end = text.index("</ssv:Parameter>", start) + len("</ssv:Parameter>")
                    text = text[:end] + text[start:end] + text[end:]
                data = text.encode()
            zout.writestr(item, data)
    assert main(["run", str(dup), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"]) == 2
    assert "appears twice in one parameter set" in one_error_line(capsys)
