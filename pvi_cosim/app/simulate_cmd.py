"""`pvi-cosim simulate FMU`: one FMU through our master, as `fmpy simulate` does (co-simulation, or
model exchange under our solver: `--interface`, `--solver`, `--relative-tolerance`).

A user can try a vendor FMU before wiring it into a scenario: the grid defaults to the FMU's
DefaultExperiment, inputs come from a table file (the `table` disturbance's semantics, columns
matched to the FMU's inputs by name), parameters from `--set NAME=VALUE`, and the result is one CSV
with `time` and the recorded variables under their own names.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core.errors import EXIT_INTERRUPTED, EXIT_OK, EXIT_SIMULATION_FAILED, BadInput
from pvi_cosim.core.results import RunResult
from pvi_cosim.core.system import INTERFACES, SOLVER_METHODS, Component, SolverOptions, System, VarRef
from pvi_cosim.core.timegrid import TimeGrid
from pvi_cosim.cosim.case_files import case_files, remove_rows
from pvi_cosim.cosim.master import simulate
from pvi_cosim.fmi.checks import fmu_info
from pvi_cosim.fmi.fmu import FmuInfo
from pvi_cosim.io.atomic import check_target, csv_writer, refuse_inputs, write_csv
from pvi_cosim.io.result_formats import describe_columns, parse_formats, write_files
from pvi_cosim.scenario.schema import parse_value
from pvi_cosim.signals.table_kind import TableSource, table_signals


class _Values(argparse.Action):
    """`--record a b`, `--start-values n v ...`, `--fmu-log [CATEGORIES]`: options that take values up
    to the next option. An argument ending in `.fmu` among them is the FMU, wherever it stands
    (`--record a b X.fmu` records a and b of X.fmu), and goes back to the FMU positional."""

    def __init__(self, *args: Any, pairs: bool = False, **kwargs: Any) -> None:
        self.pairs = pairs
        super().__init__(*args, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        items = [values] if isinstance(values, str) else list(values or [])
        fmus = [v for v in items if v.lower().endswith(".fmu")]
        items = [v for v in items if not v.lower().endswith(".fmu")]
        namespace.fmu_given_back = [*getattr(namespace, "fmu_given_back", []), *fmus]
        if self.nargs == "?":  # --fmu-log: categories or nothing
            setattr(namespace, self.dest, items[0] if items else self.const)
            return
        if not items:
            parser.error(f"{option_string}: expected {'NAME VALUE pairs' if self.pairs else 'at least one name'}")
        if self.pairs:
            if len(items) % 2:
                parser.error(f"{option_string}: expected NAME VALUE pairs, got {len(items)} words ({' '.join(items)})")
            items = [f"{n}={v}" for n, v in zip(items[::2], items[1::2], strict=True)]
        setattr(namespace, self.dest, [*(getattr(namespace, self.dest) or []), *items])


_FMPY_TYPES = {"cosimulation": "co-simulation", "modelexchange": "model-exchange"}


def _interface(text: str) -> str:
    value = _FMPY_TYPES.get(text.lower(), text.lower())
    if value not in INTERFACES:
        raise argparse.ArgumentTypeError(f"{text!r} is not one of {', '.join(INTERFACES)}")
    return value


def add_parser(sub: Any, epilog: str) -> None:
    """`simulate`'s options; each of fmpy simulate's names is an alias where it means the same (docs/cli.md)."""
    p = sub.add_parser("simulate", help="run one FMU (FMI 2.0 or 3.0, co-simulation or model exchange) as fmpy "
                       "simulate does",
                       epilog=epilog)
    p.add_argument("fmu", metavar="FMU", nargs="?", help="the .fmu file")
    p.add_argument("--start", "--start-time", type=float, dest="start",
                   help="start time [s] (default: DefaultExperiment, else 0)")
    p.add_argument("--stop", "--stop-time", type=float, dest="stop",
                   help="stop time [s] (default: DefaultExperiment, else start + 1)")
    p.add_argument("--step", "--step-size", type=float, dest="step",
                   help="communication step [s] (default: DefaultExperiment stepSize, else the output interval, "
                   "else (stop - start)/500)")
    p.add_argument("--output-interval", type=float, metavar="S", help="seconds between rows (default: the step)")
    p.add_argument("--input-file", metavar="TABLE", help="CSV (or .mat) whose first column is time and whose "
                   "other columns are named after the FMU's inputs")
    p.add_argument("--record", "--output-variables", nargs="+", action=_Values, dest="record", metavar="NAME",
                   help="variables to record (default: all outputs)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter or start value (repeatable)")
    p.add_argument("--start-values", nargs="+", action=_Values, pairs=True, dest="set", metavar="NAME VALUE",
                   help="as fmpy: name-value pairs, the same as --set NAME=VALUE for each")
    p.add_argument("--tolerance", "--relative-tolerance", type=float, dest="tolerance", metavar="RTOL",
                   help="relative tolerance for the FMU's solver, or for ours with model exchange "
                   "(default: DefaultExperiment tolerance, else 1e-6 for model exchange)")
    p.add_argument("--interface", "--fmi-type", type=_interface, default="auto", dest="interface",
                   metavar="{auto,co-simulation,model-exchange}",
                   help="which interface runs (default auto: co-simulation when the FMU has it); fmpy's "
                   "CoSimulation / ModelExchange are accepted")
    p.add_argument("--solver", type=str.lower, choices=SOLVER_METHODS, default="cvode",
                   help="model exchange: CVode (default) or the fixed-step euler / rk4 (docs/model-exchange.md)")
    p.add_argument("--max-step", type=float, metavar="S",
                   help="model exchange: CVode's largest step, or the euler / rk4 step (default: the step)")
    p.add_argument("--fmu-log", "--fmi-logging", nargs="?", const="on", action=_Values, dest="fmu_log",
                   metavar="CATEGORIES",
                   help="switch the FMU's logging on (optionally only these comma-separated categories)")
    p.add_argument("-o", "--output", "--output-file", dest="output", metavar="OUT.csv",
                   help="result file (default: <FMU name>_out.csv)")
    p.add_argument("--format", metavar="LIST", help="result files, any of csv,mat,mf4,parquet (default csv): "
                   "OUT with each format's suffix (docs/scenarios.md, Result files)")
    p.add_argument("--isolation", choices=["in-process", "process", "wine"],
                   help="run the FMU in our process, in a server process of ours, or its win64 binary under "
                   "wine (default: our process; wine when the FMU has win64 binaries only)")
    p.add_argument("--step-timeout", type=float, metavar="SECONDS", help="end the run (exit 1) when one call "
                   "into the FMU (also instantiation and initialization) takes longer")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run, fmu_given_back=[])


def fmu_argument(args: argparse.Namespace) -> Path:
    """The FMU positional, also when it stood after `--record a b` (see `_Values`)."""
    given = [*([args.fmu] if args.fmu else []), *args.fmu_given_back]
    if not given:
        raise BadInput("simulate: FMU: missing; give the .fmu file (pvi-cosim simulate FMU [options])")
    if len(given) > 1:
        raise BadInput(f"simulate: FMU: {len(given)} FMUs given ({', '.join(given)}); simulate runs one")
    return Path(given[0])


def _component_name(path: Path) -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", path.stem) or "fmu"


def _grid(info: FmuInfo, args: argparse.Namespace) -> tuple[float, float, float, float | None]:
    de = info.model_description.defaultExperiment

    def default(attr: str) -> float | None:
        value = getattr(de, attr, None) if de is not None else None
        return float(value) if value not in (None, "") else None

    start = args.start if args.start is not None else (default("startTime") or 0.0)
    stop = args.stop if args.stop is not None else default("stopTime")
    if stop is None:
        stop = start + 1.0
    step = args.step if args.step is not None else (default("stepSize") or args.output_interval
                                                     or (stop - start) / 500)
    return start, stop, step, args.output_interval


def _parameters(info: FmuInfo, items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise BadInput(f"--set {item!r}: expected NAME=VALUE")
        info.variable(name)  # BadInput with close names
        out[name] = parse_value(text)  # the scenario's YAML rules (no base-60 `1:30`)
    return out


def run(args: argparse.Namespace) -> int:
    path = fmu_argument(args).absolute()  # absolute before the FMU is loaded (an FMU may chdir)
    info = fmu_info(path)
    comp = _component_name(path)
    start, stop, step, interval = _grid(info, args)
    grid = TimeGrid.of(start, stop, step)
    params = _parameters(info, args.set)
    inputs: dict[str, list[VarRef]] = {}
    sources: dict[str, object] = {}
    if args.input_file:
        source = TableSource(str(args.input_file))
        try:
            table = source.table
        except BadInput as exc:
            raise BadInput(f"--input-file: {exc}") from None
        fmu_inputs = info.names("input")
        for column in table.columns:
            if column not in fmu_inputs:
                raise BadInput(f"--input-file: {args.input_file}: column {column!r} is not an input of "
                               f"{path.name} (inputs: {', '.join(fmu_inputs) or 'none'})")
            inputs[f"input.{column}"] = [VarRef(comp, column)]
        sources["input"] = source
    routes = {name: [(f"--input-file column {r.variable}", info.variable(r.variable)) for r in refs]
              for name, refs in inputs.items()}
    units = {key: info.units for targets in routes.values() for key, _ in targets}
    signals = table_signals(sources, routes, grid.points(), "--input-file", units) if inputs else {}
    # default: every output a CSV column can hold (String and Binary outputs are left out; an array
    # output is one column per element, y[1], y[2], ...)
    record = args.record if args.record else [n for n in info.names("output") if info.variables[n].fmi.recordable]
    columns = [e for name in record for e in info.variable(name).element_names()]
    try:
        info.interface(args.interface)
    except BadInput as exc:
        raise BadInput(f"--interface: {str(exc).partition(': ')[2]}: use --interface auto") from None
    if args.max_step is not None and not args.max_step > 0:
        raise BadInput(f"--max-step: {args.max_step!r} must be > 0")
    solver = SolverOptions(method=args.solver, rtol=args.tolerance, max_step=args.max_step)
    system = System([Component(comp, path, params, interface=args.interface, solver=solver,
                               isolation=args.isolation)],
                    [], inputs)
    if args.step_timeout is not None and not (0 < args.step_timeout <= 86400):
        raise BadInput(f"--step-timeout: {args.step_timeout:g} is not a number of seconds in (0, 86400]")
    formats = parse_formats(args.format) if args.format is not None else None  # refused before the run
    logging: Any = False
    if args.fmu_log:
        logging = True if args.fmu_log == "on" else [c.strip() for c in args.fmu_log.split(",") if c.strip()]
    to_stdout = args.output == "-"
    if to_stdout and formats not in (None, ("csv",)):
        raise BadInput("-o -: standard output takes the CSV only; give a file name for --format")
    # absolute before the FMU is loaded: an FMU's chdir() must not move the result
    out = Path(args.output if args.output else f"{path.stem}_out.csv").absolute()
    if not to_stdout:
        check_target(out)  # a folder, FIFO, link there: refused before the run
        refuse_inputs([out], [path, args.input_file])
    written: list[Path] = []
    from pvi_cosim.app.records import simulate_record

    # OUT.run.json beside the result (none for -o -): written once the result is
    run_record = None if to_stdout else simulate_record(out, path, {
        "start": start, "stop": stop, "step": step, "output_interval": interval, "tolerance": args.tolerance,
        "set": list(args.set), "input_file": args.input_file, "record": record, "formats": formats})

    def save(result: RunResult) -> None:
        # called by the master before it terminates and frees the FMU (cosim.case_files)
        own = RunResult(time=result.time,
                        columns={n: result.columns.get(f"{comp}.{n}", np.zeros(0)) for n in columns})
        if to_stdout:
            csv_writer(own)(sys.stdout)
            sys.stdout.flush()
        elif formats is None:
            written.append(write_csv(out, own))
        else:
            described = describe_columns(system, [f"{comp}.{n}" for n in columns])
            named = [dataclasses.replace(c, name=n) for n, c in zip(columns, described, strict=True)]
            written.extend(write_files(out, formats, comp, own.time, own.columns, named))

    rows = None if to_stdout else out.with_name(f"{out.stem}.partial.npy")  # every row on disk as it comes
    try:
        with case_files(rows, save):
            result = simulate(system, start=start, stop=stop, step=step, signals=signals,
                              record=[f"{comp}.{n}" for n in record], output_interval=interval,
                              tolerance=args.tolerance, fmu_logging={comp: logging}, progress=not args.quiet,
                              step_timeout=args.step_timeout, on_timeout=save)
    finally:
        if rows is not None:
            remove_rows(rows)
    # an FMU whose server process died or hung (isolation) is a failed run, not bad input
    gone = getattr(result.error, "server_gone", False)
    if len(result.time) == 0 and not result.ok and result.status != "interrupted" and not gone:
        raise BadInput(f"{path}: {result.message}")  # nothing ran: the FMU cannot be instantiated here
    if not written and not to_stdout:
        save(result)
    if run_record is not None:
        run_record.add_files(written)
        run_record.case(comp, status=result.status, message=result.message, rows=int(len(result.time)),
                        wall_time_s=round(result.wall_time_s, 3), files=[p.name for p in written])
        run_record.finish(result.status)
    shown = "standard output" if to_stdout else (written[0] if len(written) == 1 else out.with_suffix(".*"))
    out = shown  # type: ignore[assignment]
    if result.status == "interrupted":
        print(f"pvi-cosim: interrupted: {result.message} (partial results in {out})", file=sys.stderr)
        return EXIT_INTERRUPTED
    if not result.ok:
        print(f"pvi-cosim: error: {path}: {result.message} (partial results in {out})", file=sys.stderr)
        return EXIT_SIMULATION_FAILED
    if result.status == "finished_early":
        print(f"pvi-cosim: note: {path}: finished early: {result.message}", file=sys.stderr)
    if not args.quiet:
        print(f"{path.name}: {len(result.time)} rows, {result.wall_time_s:.3g} s -> {out}",
              file=sys.stderr if to_stdout else sys.stdout)
    return EXIT_OK
