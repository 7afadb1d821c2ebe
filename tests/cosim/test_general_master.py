"""The general master: FMI 2.0 and 3.0 FMUs of every variable type, table inputs, the timing of the
standard, tolerance and logging; compared bit for bit with fmpy.simulate_fmu where the conventions
agree (the C test FMUs of tests/fmus/c)."""

from __future__ import annotations

from pathlib import Path

import fmpy
import numpy as np
import pytest

from pvi_cosim.app.cli import main
from pvi_cosim.core.system import Component, System, VarRef
from pvi_cosim.cosim.master import simulate
from pvi_cosim.signals.tables import load_table

# Inputs at 0.1 s steps: a ramp, a discontinuity at 0.5 (repeated time stamp), held integer and
# Boolean steps on grid points. Values are exact in float32 so that fmpy's float32 table (it casts
# before interpolating) and ours (it casts after) agree to the bit.
TABLE2 = """time,real_in,int_in,bool_in,enum_in
0,0,1,0,1
0.5,1,2,1,2
0.5,3,-3,0,3
1,4,4,1,1
"""
TABLE3 = """time,f32_in,f64_in,i8_in,u8_in,i16_in,u16_in,i32_in,u32_in,i64_in,u64_in,bool_in,enum_in
0,0,0,-128,255,-32768,65535,-2147483648,4294967295,-9007199254740993,9007199254740993,1,1
0.5,0.5,1,1,2,3,4,5,6,7,8,0,2
0.5,0.25,3,127,0,32767,0,2147483647,0,9007199254740993,0,1,3
1,1,4,0,1,0,1,0,1,0,1,0,1
"""


def _csv(tmp_path: Path, text: str, name: str = "in.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _fmpy_input(path: Path) -> np.ndarray:
    """The table as fmpy's input array, each column in its own type (fmpy.util.read_csv would make
    every column float64 and round integers beyond 2**53)."""
    t = load_table(path)
    dtype = [("time", "f8"), *[(n, c.dtype) for n, c in t.columns.items()]]
    return np.array(list(zip(t.time.tolist(), *[c.tolist() for c in t.columns.values()], strict=True)), dtype=dtype)


def _read(path: Path) -> dict[str, list[str]]:
    """Our CSV as text cells per column (to check the bits and the integer formatting)."""
    lines = path.read_text().splitlines()
    names = lines[0].split(",")
    cols = list(zip(*(line.split(",") for line in lines[1:]), strict=True))
    return dict(zip(names, cols, strict=True))


@pytest.mark.parametrize(("name", "table"), [("Feedthrough2", TABLE2), ("Feedthrough3", TABLE3)])
def test_simulate_agrees_with_fmpy_bit_for_bit(c_fmus, tmp_path, name, table):
    inp = _csv(tmp_path, table)
    out = tmp_path / "out.csv"
    assert main(["simulate", str(c_fmus[name]), "--input-file", str(inp), "-o", str(out), "--quiet",
                 "--set", "p_string=hello"]) == 0
    ours = _read(out)
    ref = fmpy.simulate_fmu(str(c_fmus[name]), stop_time=1.0, output_interval=0.1, input=_fmpy_input(inp),
                            start_values={"p_string": "hello"})
    assert list(ours) == ["time", *[v for v in ref.dtype.names if v != "time"]] or set(ours) == set(ref.dtype.names)
    for col in ref.dtype.names:
        theirs = ref[col]
        if theirs.dtype.kind == "f":
            # %.17g reads back to the same double: compare the bits.
            assert np.array_equal(np.array(ours[col], dtype=float), theirs.astype(float)), col
        else:
            assert [int(x) for x in ours[col]] == [int(x) for x in theirs], col
    # The timing of fmpy and the standard: the row at t + h shows the input at t; the first row the
    # input at the start time, set before exitInitializationMode; right value from the repeated stamp.
    assert ours["time"][:2] == ("0", "0.10000000000000001")
    if name == "Feedthrough2":
        assert ours["int_out"][:8] == ("1", "1", "1", "1", "1", "1", "-3", "-3")
        assert ours["real_out"][6] == "3"
    else:
        assert ours["u64_out"][0] == "9007199254740993"  # beyond 2**53: integers stay integers
        assert ours["i8_out"][6] == "127"


@pytest.mark.parametrize("name", ["Counter2", "Counter3", "Event2", "Event3"])
def test_counters_and_events_agree_with_fmpy(c_fmus, tmp_path, name):
    out = tmp_path / "out.csv"
    assert main(["simulate", str(c_fmus[name]), "-o", str(out), "--quiet"]) == 0
    ours = _read(out)
    ref = fmpy.simulate_fmu(str(c_fmus[name]), stop_time=1.0, output_interval=0.1)
    for col in ref.dtype.names:
        assert [float(x) for x in ours[col]] == ref[col].astype(float).tolist(), col
    if name.startswith("Event"):
        # t_event = 0.5 is a grid point: the row at 0.5 is the first to show the event.
        assert ours["fired"] == ("0",) * 5 + ("1",) * 6


def _scenario(tmp_path: Path, c_fmus: dict[str, Path], connections: list[dict], **extra: object) -> Path:
    import yaml

    doc = {
        "name": "general",
        "components": {"c2": {"fmu": str(c_fmus["Counter2"])}, "f3": {"fmu": str(c_fmus["Feedthrough3"])},
                       "f2": {"fmu": str(c_fmus["Feedthrough2"])}},
        "connections": connections,
        "experiment": {"stop": 1.0, "step": 0.1, "order": ["c2", "f3", "f2"]},
        "record": {"variables": ["c2.count", "f3.i32_out", "f2.int_out", "f2.len_out", "f2.bool_out",
                                 "f3.f32_out", "f2.real_out", "f2.enum_out"]},
    }
    doc.update(extra)
    path = tmp_path / "general.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


GOOD = [
    {"from": "c2.count", "to": "f3.i32_in"},  # FMI 2.0 Integer -> FMI 3.0 Int32
    {"from": "f3.i32_out", "to": "f2.int_in"},  # and back
    {"from": "f3.echo_f64", "to": "f2.len_in", "scale": 0.001},  # mm -> m
    {"from": "f2.int_out", "to": "f3.f32_in", "convert": "real"},
    {"from": "f3.f32_out", "to": "f2.bool_in", "convert": "round"},
]


def test_mixed_fmi2_fmi3_scenario_with_conversions_and_a_table(c_fmus, tmp_path, capsys, recwarn):
    table = _csv(tmp_path, "time,force [N],mode\n0,0,1\n1,10,1\n1,10,3\n", "d.csv")
    path = _scenario(tmp_path, c_fmus, GOOD, disturbances={"d": {"kind": "table", "path": str(table)}},
                     inputs={"d.force": "f2.real_in", "d.mode": "f2.enum_in"})
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    cols = _read(out / "default.csv")
    # Only the signals that drive something are columns (no zero force/base_* columns).
    assert list(cols) == ["time", "c2.count", "f3.i32_out", "f2.int_out", "f2.len_out", "f2.bool_out",
                          "f3.f32_out", "f2.real_out", "f2.enum_out", "d.force", "d.mode"]
    n = [str(j) for j in range(11)]
    assert list(cols["c2.count"]) == n
    # Gauss-Seidel in order [c2, f3, f2]: each reads what the one before produced in the same step.
    assert list(cols["f3.i32_out"]) == n and list(cols["f2.int_out"]) == n
    assert list(cols["f3.f32_out"]) == ["0"] + n[:-1]  # f2.int_out of the step before, as float
    assert list(cols["f2.bool_out"]) == ["0", "0"] + ["1"] * 9  # round(f32_out) != 0 from the 2nd step
    assert [float(x) for x in cols["f2.len_out"]] == [0.0] + [0.5 * 0.001] * 10  # 0.5 mm as m
    # The table: linear in force, the mode column held into an Enumeration input.
    # (fmpy's interpolation weights w0 = (t1 - t)/(t1 - t0), 1 - w0 round to a few ulps of 10)
    assert [float(x) for x in cols["f2.real_out"]] == pytest.approx([0.0] + [k * 1.0 for k in range(10)],
                                                                    rel=0, abs=1e-14)
    assert cols["f2.enum_out"] == ("1",) * 11 and cols["d.mode"] == ("1",) * 10 + ("3",)
    assert (out / "variables.png").is_file() and not (out / "response.png").exists()
    assert not [w for w in recwarn.list if "matplotlib" in str(w.filename) or "No artists" in str(w.message)]


@pytest.mark.parametrize(("connection", "message"), [
    ({"from": "f2.real_out", "to": "f3.i8_in"},
     "connections.0: f2.real_out (Real) -> f3.i8_in (Int8): a Real output drives the Int8 input only with an "
     "explicit conversion: add `convert: round` to the connection"),
    ({"from": "f3.echo_f64", "to": "f2.len_in"},
     "connections.0: unit mismatch: f3.echo_f64 is in mm, f2.len_in in m (1 mm = 0.001 m); add `scale: 0.001`"),
    ({"from": "f3.echo_f64", "to": "f2.len_in", "scale": 0.01},
     "connections.0.scale: 0.01 does not convert mm to m (1 mm = 0.001 m)"),
    ({"from": "f3.echo_f64", "to": "f2.real_in"},
     "connections.0: unit mismatch: f3.echo_f64 is in mm, f2.real_in in N ('mm' is 0.001*m, 'N' is kg.m.s-2)"),
    ({"from": "f3.i32_out", "to": "f3.i8_in"},
     "connections.0: f3.i32_out (Int32) -> f3.i8_in (Int8): Int32 values may not fit Int8 (-128..127)"),
    ({"from": "f2.bool_out", "to": "f3.i32_in"},
     "connections.0: f2.bool_out (Boolean) -> f3.i32_in (Int32): Boolean and Int32 cannot be connected"),
])
def test_refused_connections(c_fmus, tmp_path, capsys, connection, message):
    path = _scenario(tmp_path, c_fmus, [connection])
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{path}: {message}" in err, err


def test_connections_of_the_same_quantity_in_other_spellings_are_accepted(c_fmus, tmp_path):
    # f2.real_out is declared in kg.m/s2, f3.f64_in in N: the same unit by its SI definition.
    path = _scenario(tmp_path, c_fmus, [{"from": "f2.real_out", "to": "f3.f64_in"}])
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]) == 0


@pytest.mark.parametrize(("table", "inputs", "message"), [
    ("time,x\n0,1\n2,2\n1,3\n", {"d.x": "f2.real_in"}, "d.csv: row 4, column 'time': time goes back (2 -> 1)"),
    ("time,x\n0,1\n1,nan\n", {"d.x": "f2.real_in"}, "d.csv: row 3, column 'x': must be a finite number, got nan"),
    ("time,x\n0,1\n1,2\n", {"d.zz": "f2.real_in"}, "inputs.d.zz: "),
    ("time,x\n0,1\n1,300\n", {"d.x": "f3.i8_in"}, "d.csv: row 3, column 'x': 300 does not fit f3.i8_in (Int8"),
    ("time,x\n0,1\n1,2\n", {"d.x": "f2.bool_in"}, "d.csv: row 3, column 'x': 2 is not a Boolean"),
    ("time,x\n0,1\n1,2.5\n", {"d.x": "f2.int_in"}, "d.csv: row 3, column 'x': 2.5 does not fit f2.int_in"),
])
def test_bad_tables_are_refused_before_any_fmu_runs(c_fmus, tmp_path, capsys, table, inputs, message):
    csv = _csv(tmp_path, table, "d.csv")
    path = _scenario(tmp_path, c_fmus, [], disturbances={"d": {"kind": "table", "path": str(csv)}}, inputs=inputs)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0, err
    assert not (tmp_path / "out").exists()  # refused before the run: nothing written


@pytest.mark.parametrize(("extra", "message"), [
    ({"record": {"variables": ["f2.p_string"]}}, "record.variables: f2.p_string is String"),
    ({"fmu_logging": {"nobody": True}}, "fmu_logging.nobody: no such component"),
    ({"inputs": {"nodist.x": "f2.real_in"}}, "inputs.nodist.x: no disturbance named 'nodist'"),
    ({"inputs": {"force": "f2.int_in"}}, "inputs.force: f2.int_in is Integer; the force signal drives float inputs"),
])
def test_other_refusals(c_fmus, tmp_path, capsys, extra, message):
    path = _scenario(tmp_path, c_fmus, [], **extra)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert message in err, err


def test_clocked_fmu_is_refused(c_fmus, capsys):
    assert main(["simulate", str(c_fmus["Clocked3"]), "--quiet"]) == 2
    assert "FMI 3.0 FMU with clocks (tick): clocks need event mode" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["Feedthrough2", "Feedthrough3"])
def test_tolerance_reaches_the_fmu_and_logging_is_off_by_default(c_fmus, name):
    comp = Component("f", c_fmus[name], {"fail_at": 0.3})
    system = System([comp], [], {})
    quiet = simulate(system, stop=1.0, step=0.1, record=["f.echo_int" if name.endswith("2") else "f.echo_f64"])
    assert quiet.status == "failed" and quiet.log == {"f": []}
    assert "FMU logging is off: switch it on with --fmu-log" in quiet.message
    loud = simulate(system, stop=1.0, step=0.1, fmu_logging={"f": True})
    assert "[ok] tolerance 1e-06" in loud.log["f"]  # the DefaultExperiment tolerance
    assert "step from t=0.3 failed" in loud.message  # the FMU's own last log line
    assert f"fmi{name[-1]}DoStep(0.3, 0.1) returned error at t = 0.3 s" in loud.message
    mine = simulate(System([Component("f", c_fmus[name], {})], [], {}), stop=0.2, step=0.1, tolerance=1e-4,
                    logging_on=True)
    assert "[ok] tolerance 0.0001" in mine.log["f"]


def test_simulate_refuses_bad_options(c_fmus, tmp_path, capsys):
    csv = _csv(tmp_path, "time,nonsense\n0,1\n1,2\n")
    assert main(["simulate", str(c_fmus["Feedthrough2"]), "--input-file", str(csv), "--quiet"]) == 2
    assert "column 'nonsense' is not an input of Feedthrough2.fmu (inputs: real_in" in capsys.readouterr().err
    assert main(["simulate", str(c_fmus["Feedthrough2"]), "--set", "p_int=1.5", "--quiet"]) == 2
    assert "p_int: 1.5 is not an integer (Integer)" in capsys.readouterr().err
    assert main(["simulate", str(c_fmus["Feedthrough3"]), "--record", "nope", "--quiet"]) == 2
    assert "has no variable 'nope'" in capsys.readouterr().err


def test_kernel_path_unchanged_for_real_systems(c_fmus):
    """A Real-only FMI 2.0 system still takes the C kernel (or the Real loop), not the typed loop."""
    from pvi_cosim.cosim.typed_plan import needs_typed
    from pvi_cosim.cosim.validate import RunSpec, validate

    real = System([Component("f", c_fmus["Feedthrough2"], {})], [], {"u": [VarRef("f", "real_in")]})
    checked = validate(real, RunSpec(stop=1.0, step=0.1), {"u": np.zeros(11)}, ["f.real_out"])
    assert not needs_typed(checked)
    typed = validate(real, RunSpec(stop=1.0, step=0.1), {"u": np.zeros(11)}, ["f.int_out"])
    assert needs_typed(typed)


def test_role_checks_read_fmi3_model_descriptions(c_fmus):
    from pvi_cosim.core.errors import BadInput
    from pvi_cosim.fmi.checks import fmu_info
    from pvi_cosim.fmi.roles import check_role

    info = fmu_info(c_fmus["Feedthrough3"])
    # The FMU's f64_in is in N (its own UnitDefinitions): not the controller role's V.
    with pytest.raises(BadInput, match=r"role controller variable acc_sensor \(input, V\): FMU variable 'f64_in' "
                                       r"of Feedthrough3.fmu is in N, not V"):
        check_role(info, "controller", {"acc_sensor": "f64_in", "V_valve": "f64_out"}, "s.yaml: components.c")
    with pytest.raises(BadInput, match=r"FMU variable 'i32_in' of Feedthrough3.fmu is Int32, not Real"):
        check_role(info, "controller", {"acc_sensor": "i32_in"}, "s.yaml: components.c")


def test_libcosim_engine_refuses_what_only_our_master_runs(c_fmus, tmp_path, capsys):
    pytest.importorskip("libcosimpy")
    path = _scenario(tmp_path, c_fmus, GOOD[:1], experiment={"stop": 1.0, "step": 0.1, "algorithm": "jacobi"})
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet", "--engine", "libcosim"]) == 2
    assert "components.f3: Feedthrough3.fmu is FMI 3.0; --engine libcosim runs FMI 2.0 FMUs" in capsys.readouterr().err


def test_exports_refuse_what_their_formats_cannot_carry(c_fmus, tmp_path, capsys):
    path = _scenario(tmp_path, c_fmus, GOOD[2:3])
    assert main(["export-ssp", str(path), "-o", str(tmp_path / "s.ssp")]) == 2
    assert "connections.0: export-ssp cannot carry convert: or scale:" in capsys.readouterr().err
    assert not (tmp_path / "s.ssp").exists()


def test_simulate_with_log_categories(c_fmus, tmp_path):
    out = tmp_path / "o.csv"
    assert main(["simulate", str(c_fmus["Counter3"]), "--fmu-log", "logEvents", "-o", str(out), "--quiet"]) == 0
    assert out.read_text().splitlines()[-1] == "1,10"


def test_typed_loop_gives_the_kernels_bytes_on_the_hammer(tmp_path):
    """The same PVI system through the typed loop (a `scale: 1.0` connection sends it there) and
    through the C kernel: identical CSV bytes (x * 1.0 == x, and the same calls in the same order)."""
    from pvi_cosim.app.runner import run_scenario
    from pvi_cosim.scenario.schema import Scenario

    hammer = Path(__file__).resolve().parents[2] / "scenarios" / "hammer.yaml"
    short = ["experiment.stop=2"]
    runs = {}
    for name, extra in (("kernel", []), ("typed", ["connections.0.scale=1.0"])):
        sc = Scenario.load(hammer, short + extra)
        run = run_scenario(sc, tmp_path / name, cases=["tdc"], progress=False, plots=False)
        assert run.cases[0].result.ok
        runs[name] = (tmp_path / name / "tdc.csv").read_bytes()
    assert runs["kernel"] == runs["typed"]
    assert float(runs["kernel"].splitlines()[-1].split(b",")[1]) != 0.0  # the blow at 1 s has moved the payload


def test_jacobi_hold_column_and_limits_in_the_typed_loop(c_fmus, tmp_path):
    from pvi_cosim.app.runner import run_scenario
    from pvi_cosim.scenario.schema import Scenario

    table = _csv(tmp_path, "time,force,ramp\n0,0,0\n1,10,10\n", "d.csv")
    path = _scenario(tmp_path, c_fmus, GOOD[:2],
                     disturbances={"d": {"kind": "table", "path": str(table), "columns": {"force": "hold"}}},
                     inputs={"d.force": "f2.real_in", "d.ramp": "f2.len_in"})
    sc = Scenario.load(path, ["experiment.algorithm=jacobi"])
    run = run_scenario(sc, tmp_path / "jac", progress=False, plots=False)
    r = run.cases[0].result
    assert r.ok, r.message
    # Jacobi: every FMU steps on the outputs of t_k, so each link in c2 -> f3 -> f2 adds a step of delay.
    assert r.columns["c2.count"].tolist() == list(range(11))
    assert r.columns["f3.i32_out"].tolist() == [0, *range(10)]
    assert r.columns["f2.int_out"].tolist() == [0, 0, *range(9)]
    # `columns: {force: hold}` holds the first sample until t = 1; the other column stays linear.
    assert r.columns["f2.real_out"].tolist() == [0.0] * 11
    assert r.columns["f2.len_out"][5] == pytest.approx(4.0, abs=1e-14)  # ramp at 0.4 s, shown at 0.5 s
    path = _scenario(tmp_path, c_fmus, GOOD[:2], disturbances={"d": {"kind": "table", "path": str(table)}},
                     inputs={"d.ramp": "f2.len_in"}, limits={"f2.len_out": [-1.5, 1.5]})
    bad = run_scenario(Scenario.load(path), tmp_path / "lim", progress=False, plots=False).cases[0].result
    assert bad.status == "unstable"
    assert bad.message.startswith("unstable run: f2.len_out = 2 is out of range [-1.5, 1.5] at t = 0.3 s")


def test_a_table_columns_unit_must_agree_with_its_input(c_fmus, tmp_path, capsys):
    table = _csv(tmp_path, "time,x [mm]\n0,0\n1,1\n", "d.csv")
    path = _scenario(tmp_path, c_fmus, [], disturbances={"d": {"kind": "table", "path": str(table)}},
                     inputs={"d.x": "f2.len_in"})
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    assert "inputs.d.x: column 'x' of " in (err := capsys.readouterr().err)
    assert "d.csv is in mm, f2.len_in in m (1 mm = 0.001 m); write the column in m" in err


def test_run_fmu_log_switches_every_fmus_logging_on(c_fmus, tmp_path, capsys):
    import json

    comps = {"f2": {"fmu": str(c_fmus["Feedthrough2"]), "parameters": {"fail_at": 0.3}}}
    path = _scenario(tmp_path, c_fmus, [], components=comps, experiment={"stop": 1.0, "step": 0.1},
                     record={"variables": ["f2.real_out"]})
    for flag, expected in (([], "FMU logging is off"),
                           (["--fmu-log"], "[ok] stepped to t=0.3 | [error] step from t=0.3 failed")):
        out = tmp_path / f"out{len(flag)}"
        assert main(["run", str(path), "--out", str(out), "--quiet", "--no-plots", *flag]) == 1
        message = json.loads((out / "metrics.json").read_text())["cases"]["default"]["message"]
        assert expected in message, message
    capsys.readouterr()


def test_a_value_beyond_float32_ends_the_run_cleanly(c_fmus):
    s = System([Component("f", c_fmus["Feedthrough3"], {})], [], {"u": [VarRef("f", "f32_in")]})
    r = simulate(s, stop=0.3, step=0.1, signals={"u": np.array([0.0, 1e39, 0.0, 0.0])}, record=["f.f32_out"])
    # 1e39 becomes +inf in the Float32 input, so the output is non-finite: unstable, with the rows kept.
    assert r.status == "unstable" and r.message == "unstable run: f.f32_out is non-finite at t = 0.2 s"
    assert len(r.time) == 3
