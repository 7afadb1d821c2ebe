"""Malformed scenarios, generated: every one ends in exit code 2 with one stderr line naming the file
and the key, never a traceback or a hang. Runs `pvi_cosim.app.cli.main` in-process (fast); two cases
also go through a real subprocess.

The base document is the shipped hammer scenario cut to 0.05 s, so a malformed input that slipped
through every check would run (and fail the test on its exit code) in about a second, not hang.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from pvi_cosim.app.cli import main
from pvi_cosim.scenario.schema import MAX_EXPANDED_NODES, load_yaml
from pvi_cosim.toolchain.build import builtin_path

ROOT = Path(__file__).resolve().parents[2]
BASE: dict = yaml.safe_load((ROOT / "scenarios" / "hammer.yaml").read_text())
BASE["experiment"]["stop"] = 0.05
BASE["disturbances"]["blow"]["times"] = [0.01]

# Bounded and reproducible in CI: 25 examples per property, each allowed 10 s (a malformed file takes
# milliseconds; the deadline turns a hang or a slow path into a failure, not a stuck suite).
FUZZ = settings(max_examples=25, deadline=timedelta(seconds=10), derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(scope="module", autouse=True)
def _built_ins() -> None:
    # Build (or find cached) the built-in FMUs once, so no example pays for a build inside its deadline.
    for name in ("PviPlant", "TdcController"):
        builtin_path(name)


# -- helpers ---------------------------------------------------------------------------------


def paths(node: Any, prefix: tuple = ()) -> Iterator[tuple[tuple, Any]]:
    """Every (path, value) in the document, containers included."""
    yield prefix, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from paths(v, (*prefix, i))


NUMERIC = [p for p, v in paths(BASE) if p and isinstance(v, int | float) and not isinstance(v, bool)]
SCALARS = [p for p, v in paths(BASE) if p and not isinstance(v, dict | list)]
MAPPINGS = [p for p, v in paths(BASE) if isinstance(v, dict)]


def edited(path: tuple, value: Any = None, *, delete: bool = False) -> dict:
    import copy

    doc = copy.deepcopy(BASE)
    node = doc
    for part in path[:-1]:
        node = node[part]
    if delete:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


def key_of(path: tuple) -> str:
    """The innermost mapping key on `path` (list indices are not keys)."""
    return next(str(p) for p in reversed(path) if isinstance(p, str))


def run_cli(capsys: pytest.CaptureFixture, content: bytes | str | dict | None, *,
            as_dir: bool = False) -> tuple[int, str, Path]:
    with tempfile.TemporaryDirectory(prefix="pvi-fuzz-") as tmp:
        path = Path(tmp) / "bad.yaml"
        if as_dir:
            path.mkdir()
        elif isinstance(content, dict):
            path.write_text(yaml.safe_dump(content, sort_keys=False))
        elif isinstance(content, str):
            path.write_text(content)
        else:
            path.write_bytes(content or b"")
        capsys.readouterr()
        t0 = time.monotonic()
        rc = main(["run", str(path), "--out", str(Path(tmp) / "out"), "--quiet", "--no-plots"])
        elapsed = time.monotonic() - t0
        err = capsys.readouterr().err
    assert elapsed < 20, f"took {elapsed:.1f} s"
    return rc, err, path


def assert_bad_input(rc: int, err: str, path: Path, *keys: str) -> str:
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    line = lines[0]
    assert line.startswith(f"pvi-cosim: error: {path}: "), line
    for key in keys:
        assert key in line, f"{key!r} not named in: {line}"
    return line


# -- schema-level malformations --------------------------------------------------------------


WRONG_FOR_NUMBER = st.sampled_from(["soon", "1.0.0", {"zz": 1}, [[1]], [], True])
WRONG_FOR_TEXT = st.sampled_from([{"zz": 1}, [[1]], [{"a": None}]])
WRONG_FOR_BOOL = st.sampled_from(["maybe", {"zz": 1}, [[1]], 2.5])


@FUZZ
@given(data=st.data())
def test_wrong_types(capsys, data):
    path = data.draw(st.sampled_from(SCALARS), label="path")
    value = _value_at(path)
    if isinstance(value, bool):
        wrong = data.draw(WRONG_FOR_BOOL)
    elif isinstance(value, int | float):
        wrong = data.draw(WRONG_FOR_NUMBER)
    else:
        wrong = data.draw(WRONG_FOR_TEXT)
    rc, err, file = run_cli(capsys, edited(path, wrong))
    assert_bad_input(rc, err, file, key_of(path))


def _value_at(path: tuple) -> Any:
    node: Any = BASE
    for p in path:
        node = node[p]
    return node


REQUIRED = [("name",), ("components",), ("experiment",), ("experiment", "stop"), ("components", "plant", "fmu"),
            ("components", "controller", "fmu"), ("connections", 0, "from"), ("connections", 1, "to"),
            ("disturbances", "blow", "kind")]


@pytest.mark.parametrize("path", REQUIRED, ids=lambda p: ".".join(map(str, p)))
def test_missing_required_key(capsys, path):
    rc, err, file = run_cli(capsys, edited(path, delete=True))
    assert_bad_input(rc, err, file, key_of(path))


@FUZZ
@given(where=st.sampled_from(MAPPINGS), name=st.from_regex(r"zz_[a-z]{1,8}", fullmatch=True),
       value=st.one_of(st.integers(-5, 5), st.text(max_size=5), st.booleans()))
def test_unknown_keys(capsys, where, name, value):
    doc = edited((*where, name), value) if where else {**BASE, name: value}
    rc, err, file = run_cli(capsys, doc)
    assert_bad_input(rc, err, file, name)


@FUZZ
@given(step=st.one_of(st.floats(max_value=0.0, allow_nan=False, allow_infinity=False), st.integers(max_value=0)))
def test_zero_or_negative_step(capsys, step):
    rc, err, file = run_cli(capsys, edited(("experiment", "step"), step))
    assert_bad_input(rc, err, file, "experiment.step")


@FUZZ
@given(start=st.floats(-1e6, 1e6), back=st.floats(0.0, 1e6))
def test_stop_not_after_start(capsys, start, back):
    doc = edited(("experiment", "start"), start)
    doc["experiment"]["stop"] = start - back
    rc, err, file = run_cli(capsys, doc)
    assert_bad_input(rc, err, file, "experiment", "stop")


@FUZZ
@given(n=st.integers(1, 5000), frac=st.floats(0.05, 0.95))
def test_step_that_does_not_divide(capsys, n, frac):
    rc, err, file = run_cli(capsys, edited(("experiment", "step"), 0.05 / (n + frac)))
    assert_bad_input(rc, err, file, "experiment", "divide")


@FUZZ
@given(interval_steps=st.floats(0.05, 50).filter(lambda x: abs(x - round(x)) > 0.01))
def test_record_interval_not_a_multiple(capsys, interval_steps):
    rc, err, file = run_cli(capsys, edited(("record", "interval"), 0.001 * interval_steps))
    assert_bad_input(rc, err, file, "record.interval")


@FUZZ
@given(path=st.sampled_from(NUMERIC), value=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_nan_and_inf_anywhere(capsys, path, value):
    rc, err, file = run_cli(capsys, edited(path, value))
    line = assert_bad_input(rc, err, file, key_of(path))
    assert "finite" in line


@FUZZ
@given(path=st.sampled_from(NUMERIC),
       value=st.one_of(st.floats(1.01e15, 1e308), st.floats(-1e308, -1.01e15), st.integers(min_value=10**16)))
def test_absurd_magnitudes(capsys, path, value):
    rc, err, file = run_cli(capsys, edited(path, value))
    assert_bad_input(rc, err, file, key_of(path))


@pytest.mark.parametrize("path, value, pattern", [
    (("components", "plant", "parameters", "noise_seed"), 2**31, "noise_seed"),  # fmi2Integer is a C int
    (("experiment", "step"), 1e-12, "experiment"),  # 5e10 steps
    (("cases", "tdc", "components", "controller", "parameters", "Mbar_p"), "x", "Mbar_p"),
    (("cases", "tdc", "components", "controller", "parameters", "Mbar_p"), math.nan, "Mbar_p"),
    (("experiment", "step_timeout"), -1, "experiment.step_timeout"),
])
def test_specific_bad_values(capsys, path, value, pattern):
    rc, err, file = run_cli(capsys, edited(path, value))
    assert_bad_input(rc, err, file, pattern)


# -- file-level malformations ----------------------------------------------------------------

TEXT = yaml.safe_dump(BASE, sort_keys=False)


@FUZZ
@given(at=st.integers(0, len(TEXT.encode())),
       junk=st.sampled_from([b"\xff", b"\xfe\xfe", b"\xc3\x28", b"\xa0\xa1", b"\xf0\x28\x8c\xbc", b"\xed\xa0\x80"]))
def test_non_utf8_bytes(capsys, at, junk):
    raw = TEXT.encode()
    rc, err, file = run_cli(capsys, raw[:at] + junk + raw[at:])
    assert_bad_input(rc, err, file, "not UTF-8", "line")


@pytest.mark.parametrize("text", ["", "\n\n", "   \n", "# just a comment\n", "---\n", "--- \n...\n"])
def test_empty_files(capsys, text):
    rc, err, file = run_cli(capsys, text)
    assert_bad_input(rc, err, file, "empty")


@pytest.mark.parametrize("text, pattern", [
    ("- 1\n- 2\n", "mapping"), ("42\n", "mapping"), ("name: [unclosed\n", "invalid YAML"),
    ("name: x\n\tcomponents: {}\n", "invalid YAML"), ("? [1, 2]\n: 3\n", "mapping key must be a plain value"),
    ("a: &x [1, *x]\n", "refers to the node that contains it"), ("a: *nowhere\n", "invalid YAML"),
    ("a: !!python/object:os.system {}\n", "invalid YAML"), ("a: " + "[" * 500 + "]" * 500 + "\n", "nests"),
])
def test_broken_yaml(capsys, text, pattern):
    rc, err, file = run_cli(capsys, text)
    assert_bad_input(rc, err, file, pattern)


def test_directory_instead_of_file(capsys):
    rc, err, file = run_cli(capsys, None, as_dir=True)
    assert_bad_input(rc, err, file, "not a file")


def test_missing_file(capsys, tmp_path):
    rc = main(["run", str(tmp_path / "nope.yaml"), "--quiet"])
    err = capsys.readouterr().err
    assert_bad_input(rc, err, tmp_path / "nope.yaml", "not found")


DUPLICABLE = [i for i, line in enumerate(TEXT.splitlines()) if re.match(r"^\s*[A-Za-z_][\w.]*: \S", line)]


@FUZZ
@given(i=st.sampled_from(DUPLICABLE))
def test_duplicate_keys(capsys, i):
    lines = TEXT.splitlines()
    key = lines[i].split(":")[0].strip()
    rc, err, file = run_cli(capsys, "\n".join([*lines[: i + 1], lines[i], *lines[i + 1:]]) + "\n")
    assert_bad_input(rc, err, file, f"duplicate key '{key}'", f"line {i + 2}")


def laughs(width: int, depth: int, merge: bool = False) -> str:
    """Anchors that expand to width**depth scalars, in one value (the only place a strict schema leaves)."""
    if merge:  # the same with merge keys: each level merges the previous mapping `width` times
        levels = ["&m0 {k: v}", *[f"&m{i} {{<<: [{', '.join([f'*m{i - 1}'] * width)}]}}" for i in range(1, depth)]]
    else:
        levels = [f"&a0 [{', '.join(['lol'] * width)}]",
                  *[f"&a{i} [{', '.join([f'*a{i - 1}'] * width)}]" for i in range(1, depth)]]
    return "[" + ", ".join(levels) + "]"


@FUZZ
@given(width=st.integers(4, 12), depth=st.integers(8, 14),
       where=st.sampled_from(["description", "disturbances.blow.times", "components.plant.parameters.x_p0",
                              "cases.tdc.description", "limits.plant.x_p"]),
       merge=st.booleans())
def test_billion_laughs_is_refused_quickly(capsys, width, depth, where, merge):
    assume(width**depth > 2 * MAX_EXPANDED_NODES)
    doc = TEXT.rstrip("\n") + "\n"
    payload = laughs(width, depth, merge)
    parts = where.split(".")
    if len(parts) == 1:
        doc = doc.replace(f"{parts[0]}:", f"{parts[0]}: {payload}\nx_{parts[0]}:", 1)
    else:
        doc += "\n# payload\n" + "".join(f"{'  ' * i}{p}:\n" for i, p in enumerate(parts[:-1])) + \
            f"{'  ' * (len(parts) - 1)}{parts[-1]}: {payload}\n"
    rc, err, file = run_cli(capsys, doc)
    # The expansion check runs on the composed document, before duplicate keys or the schema are
    # looked at, whatever key the payload sits under.
    assert_bad_input(rc, err, file)
    assert "aliases expand" in err and f"{where}[" in err, err  # names the key that holds the payload


def test_billion_laughs_memory_and_time(tmp_path):
    path = tmp_path / "lol.yaml"
    path.write_text(TEXT + "x: " + laughs(10, 9) + "\n")  # 10**9 scalars when expanded
    tracemalloc.start()
    t0 = time.monotonic()
    from pvi_cosim.core.errors import BadInput

    with pytest.raises(BadInput, match="aliases expand to more than"):
        load_yaml(path)
    elapsed = time.monotonic() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert elapsed < 5 and peak < 50e6, (elapsed, peak)


def test_legitimate_anchors_still_work(tmp_path):
    text = TEXT.replace("  controller:\n    fmu: TdcController\n    role: controller\n    parameters:",
                        "  controller:\n    fmu: TdcController\n    role: controller\n    parameters: &gains", 1)
    assert "&gains" in text
    text = text.replace("      controller:\n        parameters:\n          enabled: true",
                        "      controller:\n        parameters:\n          <<: *gains\n          enabled: true", 1)
    assert "*gains" in text
    path = tmp_path / "ok.yaml"
    path.write_text(text)
    doc = load_yaml(path)
    assert doc["cases"]["tdc"]["components"]["controller"]["parameters"]["Mbar_p"] == 0.04


# -- through a real process ------------------------------------------------------------------


@pytest.mark.parametrize("content, pattern", [
    (("x: " + laughs(10, 9) + "\n").encode(), "aliases expand"),
    (b"name: \xff\xfe\n", "not UTF-8"),
])
def test_subprocess_bad_input(tmp_path, content, pattern):
    path = tmp_path / "bad.yaml"
    path.write_bytes(TEXT.encode() + content if pattern == "aliases expand" else content)
    p = subprocess.run([sys.executable, "-m", "pvi_cosim", "run", str(path), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith(f"pvi-cosim: error: {path}: ") and pattern in lines[0]


# -- options and referenced files ------------------------------------------------------------


def _cli_one_line(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    capsys.readouterr()
    rc = main(["run", *args, "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return rc, lines[0]


LAUGHS_9 = laughs(10, 9)


@pytest.mark.parametrize("override, pattern", [
    (f"description={LAUGHS_9}", "--set description[5]: aliases expand"),
    ("description=&r [1, *r]", "--set description[1]: an alias refers to"),
    ("experiment.stop=.nan", "experiment.stop: must be a finite number"),
    ("experiment.step=yes", "experiment.step"),
    ("components.plant.parameters.m_p=1.0e+400", "components.plant.parameters.m_p: must be a finite number"),
    ("components.plant.parameters.m_p=1e400", "components.plant.parameters.m_p"),  # YAML 1.1: a string
])
def test_bad_overrides(capsys, tmp_path, override, pattern):
    rc, line = _cli_one_line(capsys, str(ROOT / "scenarios" / "hammer.yaml"), "--out", str(tmp_path),
                             "--set", override)
    assert rc == 2 and pattern in line, line


@pytest.mark.parametrize("kind", ["text", "empty", "folder", "truncated"])
def test_unreadable_fmu_files_name_the_scenario_key(capsys, tmp_path, kind):
    fmu = tmp_path / "Vendor.fmu"
    if kind == "folder":
        fmu.mkdir()
    else:
        built = builtin_path("PviPlant")
        fmu.write_bytes({"text": b"not a zip\n", "empty": b"", "truncated": built.read_bytes()[:300]}[kind])
    scenario = tmp_path / "s.yaml"
    scenario.write_text(TEXT.replace("fmu: PviPlant", f"fmu: {fmu}"))
    rc, line = _cli_one_line(capsys, str(scenario), "--out", str(tmp_path / "o"))
    assert rc == 2 and line.startswith(f"pvi-cosim: error: {scenario}: components.plant.fmu: "), line


@pytest.mark.parametrize("where", ["/proc/no/such/dir", "a_file"])
def test_unwritable_output_folder_is_bad_input(capsys, tmp_path, where):
    out = tmp_path / where if where == "a_file" else Path(where)
    if where == "a_file":
        out.write_text("x")
    scenario = tmp_path / "s.yaml"
    scenario.write_text(TEXT)
    rc, line = _cli_one_line(capsys, str(scenario), "--out", str(out))
    assert rc == 2 and line.startswith(f"pvi-cosim: error: --out {out}: cannot write results there"), line


def _csv_scenario(tmp: Path, content: bytes, **extra: object) -> Path:
    (tmp / "ground.csv").write_bytes(content)
    doc = yaml.safe_load((ROOT / "scenarios" / "seismic.yaml").read_text())
    doc["experiment"]["stop"] = 0.05
    doc["disturbances"] = {"quake": {"kind": "csv", "path": "ground.csv", **extra}}
    path = tmp / "s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


GOOD_ROWS = "".join(f"{i * 0.01:.2f},{(-1) ** i * 0.1}\n" for i in range(20))


@FUZZ
@given(content=st.one_of(
    st.sampled_from([b"", b"t,a\n", b"t,a\n0,1\n0.1,2\n", ("t,a\n" + GOOD_ROWS).replace("0.05,", "x,").encode(),
                     ("t,a\n" + GOOD_ROWS[::-1]).encode(), ("t,a\n" + GOOD_ROWS + "0.3,nan\n").encode(),
                     ("t,a\n" + GOOD_ROWS + "0.4\n").encode(), ("t,a\n" + GOOD_ROWS).encode() + b"0.5,\xff\n"]),
    st.binary(min_size=1, max_size=200)))
def test_malformed_csv_records(capsys, content):
    with tempfile.TemporaryDirectory() as tmp:
        path = _csv_scenario(Path(tmp), content)
        capsys.readouterr()
        rc = main(["run", str(path), "--out", str(Path(tmp) / "o"), "--quiet", "--no-plots"])
        err = capsys.readouterr().err
        assert_bad_input(rc, err, path, "disturbances.quake")


@pytest.mark.parametrize("extra, pattern", [({"accel_column": 5}, "fewer columns"),
                                            ({"accel_column": "acc"}, "no column 'acc'")])
def test_csv_record_columns(capsys, tmp_path, extra, pattern):
    path = _csv_scenario(tmp_path, ("t,a\n" + GOOD_ROWS).encode(), **extra)
    rc = main(["run", str(path), "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    assert_bad_input(rc, capsys.readouterr().err, path, "disturbances.quake.path", pattern)
