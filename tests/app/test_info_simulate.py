"""`pvi-cosim info FMU` against fmpy's own reading, and `simulate`'s fmpy flag names and argument parsing."""

from __future__ import annotations

import argparse
from pathlib import Path

import fmpy
import pytest

from pvi_cosim.app.cli import build_parser, main
from pvi_cosim.toolchain.build import builtin_path
from pvi_cosim.toolchain.native import native_path


@pytest.fixture(scope="module")
def plant() -> Path:
    return builtin_path("PviPlant")


@pytest.mark.parametrize("fmu", ["PviPlant", "NativePviPlant"])
def test_info_shows_what_fmpy_reads(capsys, fmu):
    path = builtin_path(fmu) if fmu == "PviPlant" else native_path(fmu)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    md = fmpy.read_model_description(str(path))
    head = {k: v.strip() for k, _, v in (line.strip().partition("  ") for line in out.splitlines()[2:14])}
    assert head["FMI version"] == md.fmiVersion
    # the native plant has both interfaces (docs/model-exchange.md), the pythonfmu one co-simulation only
    assert head["Interfaces"] == ("Co-Simulation, Model Exchange" if fmu == "NativePviPlant" else "Co-Simulation")
    assert head["Platforms"] == ", ".join(fmpy.supported_platforms(str(path)))
    assert head["Generation tool"] == md.generationTool
    assert f"step size   {md.defaultExperiment.stepSize}" in out
    table = out.split("\nVariables (all: ")[1].splitlines()
    assert table[0] == f"{len(md.modelVariables)})"
    rows = {line.split()[0]: line.split() for line in table[3:] if line.strip()}
    assert len(rows) == len(md.modelVariables)
    for v in md.modelVariables:
        row = rows[v.name]
        assert row[1:4] == [v.causality, v.variability, v.type], v.name
        if v.unit:
            assert row[4] == v.unit, v.name
        if v.start is not None:
            assert str(v.start) in row, v.name


def test_info_filters_by_causality(capsys, plant):
    assert main(["info", str(plant), "--causality", "input"]) == 0
    out = capsys.readouterr().out
    md = fmpy.read_model_description(str(plant))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    listed = [line.split()[0] for line in out.split("\nVariables (input: ")[1].splitlines()[3:] if line.strip()]
    assert listed == inputs and inputs


@pytest.mark.parametrize("args, pattern", [
    (["info", "nope.fmu"], "nope.fmu: FMU file not found"),
    (["info", "{plant}", "--causality", "inptu"], "--causality: inptu: not a causality"),
])
def test_info_bad_input_is_one_line_exit_2(capsys, plant, args, pattern):
    assert main([a.format(plant=plant) for a in args]) == 2
    err = capsys.readouterr().err
    assert pattern in err and err.count("\n") == 1


def test_info_on_a_text_file_is_refused(tmp_path, capsys):
    bad = tmp_path / "x.fmu"
    bad.write_text("not a zip")
    assert main(["info", str(bad)]) == 2
    assert "x.fmu" in capsys.readouterr().err


def _simulate(tmp_path: Path, name: str, *args: str) -> bytes:
    out = tmp_path / f"{name}.csv"
    assert main(["simulate", *[a.replace("OUT", str(out)) for a in args], "--quiet"]) == 0
    return out.read_bytes()


def test_fmpys_flag_names_give_the_same_result(tmp_path, plant):
    ours = _simulate(tmp_path, "ours", str(plant), "--start", "0", "--stop", "0.05", "--step", "0.001",
                     "--output-interval", "0.002", "--record", "a_p", "x_p", "--set", "F_d=-100",
                     "--set", "m_p=90", "--tolerance", "1e-6", "-o", "OUT")
    fmpys = _simulate(tmp_path, "fmpy", str(plant), "--start-time", "0", "--stop-time", "0.05", "--step-size",
                      "0.001", "--output-interval", "0.002", "--output-variables", "a_p", "x_p",
                      "--start-values", "F_d", "-100", "m_p", "90", "--relative-tolerance", "1e-6",
                      "--output-file", "OUT")
    assert ours == fmpys
    lines = ours.decode().splitlines()
    assert lines[0] == "time,a_p,x_p" and len(lines) == 1 + 26  # 0 to 0.05 s every 2 ms
    assert float(lines[-1].split(",")[2]) < 0  # the force pushed the payload down: the values arrived


def test_the_fmu_may_follow_a_list_option(tmp_path, plant):
    first = _simulate(tmp_path, "first", str(plant), "--stop", "0.01", "--record", "a_p", "x_p", "-o", "OUT")
    after = _simulate(tmp_path, "after", "--record", "a_p", "x_p", str(plant), "--stop", "0.01", "-o", "OUT")
    pairs = _simulate(tmp_path, "pairs", "--stop", "0.01", "--record", "a_p", "x_p", "--start-values",
                      "F_d", "0", str(plant), "-o", "OUT")
    assert first == after == pairs
    assert first.decode().splitlines()[0] == "time,a_p,x_p"


def test_fmu_log_does_not_swallow_the_fmu():
    args = build_parser().parse_args(["simulate", "--fmu-log", "x.fmu"])
    assert args.fmu_log == "on" and args.fmu_given_back == ["x.fmu"]
    args = build_parser().parse_args(["simulate", "x.fmu", "--fmi-logging", "logStatusError"])
    assert args.fmu_log == "logStatusError" and args.fmu == "x.fmu"


@pytest.mark.parametrize("args, pattern", [
    (["simulate", "--record", "a_p", "--stop", "1"], "simulate: FMU: missing"),
    (["simulate", "{plant}", "--record", "a_p", "{plant}"], "simulate: FMU: 2 FMUs given"),
])
def test_a_missing_or_doubled_fmu_is_one_line_exit_2(capsys, plant, args, pattern):
    assert main([a.format(plant=plant) for a in args]) == 2
    err = capsys.readouterr().err
    assert pattern in err and err.count("\n") == 1


def test_odd_start_values_are_refused_by_the_parser(capsys, plant):
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args(["simulate", str(plant), "--start-values", "F_d"])
    assert info.value.code == 2
    assert "--start-values: expected NAME VALUE pairs" in capsys.readouterr().err


def test_every_fmpy_simulate_flag_we_alias_is_one_of_fmpys():
    """The aliases are fmpy's own names (fmpy.command_line's parser), not names we made up."""
    import fmpy.cli as fcl

    source = Path(fcl.__file__).read_text()
    sub = next(a for a in build_parser()._subparsers._group_actions if isinstance(a, argparse._SubParsersAction))
    ours = {s for a in sub.choices["simulate"]._actions for s in a.option_strings}
    aliases = {"--start-time", "--stop-time", "--step-size", "--output-interval", "--input-file",
               "--output-variables", "--output-file", "--start-values", "--relative-tolerance", "--fmi-logging"}
    assert aliases <= ours
    for flag in aliases:
        assert f"'{flag}'" in source, flag
