"""`pvi-cosim` command line.

Exit codes: 0 ok; 1 simulation failure (an FMU error, an unstable run); 2 bad input (scenario,
option, missing file); 130 interrupted (Ctrl-C or SIGTERM; results computed so far are written).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from pvi_cosim import engines
from pvi_cosim.core.errors import (
    EXIT_BAD_INPUT,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_SIMULATION_FAILED,
    BadInput,
    PviCosimError,
)

EPILOG = "exit codes: 0 ok, 1 simulation failure, 2 bad input, 130 interrupted"


def _cmd_build(args: argparse.Namespace) -> int:
    from pvi_cosim.toolchain.build import build_all
    from pvi_cosim.toolchain.native import build_native

    out = Path(args.out) if args.out else None
    if args.fmi != 2 and not args.native:
        raise BadInput(f"--fmi {args.fmi}: only the native FMUs are built for FMI 3.0; add --native")
    if args.native:
        built = build_native(out, force=args.force, fmi=args.fmi)
    else:
        built = build_all(out, force=args.force)
    for name, path in built.items():
        print(f"{name}: {path}")
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    from pvi_cosim.app.runner import run_scenario
    from pvi_cosim.app.summary import print_summary
    from pvi_cosim.core import interrupts
    from pvi_cosim.scenario.schema import Scenario

    if args.step_timeout is not None and not (0 < args.step_timeout <= 86400):
        raise BadInput(f"--step-timeout: {args.step_timeout:g} is not a number of seconds in (0, 86400]")
    formats = None
    if args.format is not None:
        from pvi_cosim.io.result_formats import parse_formats

        formats = parse_formats(args.format)
    if Path(args.scenario).suffix.lower() == ".ssp":
        from pvi_cosim.io.ssp_import import load_ssp

        with load_ssp(Path(args.scenario), args.set, args.scenario_file) as scenario:
            out_dir = Path(args.out) if args.out else Path("results") / scenario.name
            run = run_scenario(scenario, out_dir, cases=args.case or None, progress=not args.quiet,
                               plots=not args.no_plots, step_timeout=args.step_timeout, engine=args.engine,
                               formats=formats, fmu_log=args.fmu_log)
    else:
        if args.scenario_file:
            raise BadInput("--scenario: only for an SSP archive (run SCENARIO.ssp --scenario FILE.yaml)")
        scenario = Scenario.load(Path(args.scenario), args.set)
        out_dir = Path(args.out) if args.out else Path("results") / scenario.name
        run = run_scenario(scenario, out_dir, cases=args.case or None, progress=not args.quiet,
                           plots=not args.no_plots, step_timeout=args.step_timeout, engine=args.engine,
                               formats=formats, fmu_log=args.fmu_log)
    print_summary(run)
    status = run.status
    bad = next((c for c in run.cases if c.result.status == "interrupted" or not c.as_expected), None)
    if bad is None and run.interrupted:
        done = ", ".join(c.name for c in run.cases) or "none"
        print(f"pvi-cosim: interrupted{interrupts.flag().by}: {scenario.where}: between cases "
              f"(complete: {done}; results in {out_dir})", file=sys.stderr)
    elif bad is not None:
        # One line on stderr as for every other error (the summary on stdout has the details too).
        label = "interrupted" if status == "interrupted" else "error"
        what = bad.result.message if not bad.result.ok else (
            f"expected to end {bad.expect} (cases.{bad.name}.expect) but ran to the end; the instability it "
            "demonstrates is gone")
        print(f"pvi-cosim: {label}: {scenario.where}: case {bad.name}: {what} "
              f"({'partial ' if bad.metrics.get('partial') else ''}results in {out_dir})", file=sys.stderr)
    if status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if status == "ok" else EXIT_SIMULATION_FAILED


def _export_case(scenario, case: str | None) -> str:  # noqa: ANN001 - a Scenario
    if case is None:
        if len(scenario.cases) != 1:
            raise BadInput(f"{scenario.where}: --case: the scenario has cases {', '.join(scenario.cases)}; "
                           "pick the one to export")
        return scenario.cases[0]
    return case


def _cmd_export_ssp(args: argparse.Namespace) -> int:
    from pvi_cosim.io.ssp_export import export_ssp
    from pvi_cosim.scenario.schema import Scenario

    scenario = Scenario.load(Path(args.scenario), args.set)
    print(export_ssp(scenario, _export_case(scenario, args.case), Path(args.output),
                     self_contained=args.self_contained))
    return EXIT_OK


def _cmd_export_fmu(args: argparse.Namespace) -> int:
    from pvi_cosim.io.container import export_container_fmu
    from pvi_cosim.scenario.schema import Scenario

    scenario = Scenario.load(Path(args.scenario), args.set)
    print(export_container_fmu(scenario, _export_case(scenario, args.case), Path(args.output), native=args.native))
    return EXIT_OK


def _passthrough(module: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        import importlib

        return importlib.import_module(f"pvi_cosim.{module}").main(args.rest)

    return run


# Commands with their own argparse: every option is handed over unchanged.
PASSTHROUGH = {
    "calibrate": ("design.calibrate", "fit the diaphragm to the paper's passive figures (docs/calibration.md)"),
    "report": ("app.report", "run the paper's experiments; write report.md, report.html, paper_comparison.json"),
    "calibrate-noise": ("design.noise_calibration",
                        "fit the converter noise to the paper's TDE error (docs/calibration.md)"),
    "design-levelling": ("design.levelling_study",
                         "levelling gains and margins for a controller case (docs/levelling.md)"),
    "settling-study": ("design.settling_study", "candidates for the hammer settling-time gap (docs/findings.md)"),
    "tune-pid": ("design.pid_tuning", "tune the PID baseline for the hammer settling time (docs/pid.md)"),
    "tune-tdc": ("design.tdc_search", "grid search of TDC gains beating the paper's TDC (docs/findings.md)"),
}


def _cmd_sweep(args: argparse.Namespace) -> int:
    from pvi_cosim.app.sweep import FINAL_STATUSES, run_sweep
    from pvi_cosim.app.sweep_cluster import TlsFiles
    from pvi_cosim.app.sweepfile import Sweep

    sweep = Sweep.load(Path(args.sweep))
    out_dir = Path(args.out) if args.out else Path("results") / "sweeps" / sweep.name
    tls = TlsFiles(args.tls_ca_file, args.tls_cert, args.tls_key)
    run = run_sweep(sweep, out_dir, scheduler=args.scheduler, workers=args.workers, progress=not args.quiet,
                    keep_series=args.keep_series, plots=not args.no_plots, connect_timeout=args.connect_timeout,
                    dashboard=args.dashboard, tls=tls)
    counts = ", ".join(f"{k} {v}" for k, v in sorted(run.counts().items()))
    retried = f"; {run.retried} re-run after their worker died" if run.retried else ""
    print(f"sweep {run.sweep}: {len(run.rows)} points ({run.ran} run now, {run.skipped} already done{retried}): "
          f"{counts}")
    print(f"  {run.wall_time_s:.1f} s wall; this process's peak memory {run.peak_rss_mb:.0f} MB")
    for path in run.files:
        print(f"  {path}")
    for row in [r for r in run.rows if r["status"] not in ("ok", "pending")][:5]:
        print(f"  point {row['index']} {row['status']}: {row['reason']}")
    if run.lost is not None:
        print(f"pvi-cosim: error: {run.lost}", file=sys.stderr)
        return EXIT_SIMULATION_FAILED
    if run.interrupted:
        print("pvi-cosim: interrupted; the same command continues with the points not yet run", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK if all(r["status"] in FINAL_STATUSES for r in run.rows) else EXIT_SIMULATION_FAILED


def _cmd_bench(args: argparse.Namespace) -> int:
    from pvi_cosim.app.bench import run_bench
    from pvi_cosim.core.errors import BadInput

    if args.stop is not None and not args.stop > 0:
        raise BadInput(f"--stop: must be positive, got {args.stop:g}")
    run_bench(quick=args.quick, stop=args.stop, json_path=Path(args.json) if args.json else None)
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pvi-cosim", description="FMI co-simulation of an active pneumatic "
                                     "vibration isolator with Time Delay Control.", epilog=EPILOG)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("build", help="build the built-in FMUs (cached; rebuilt when a source changes)",
                       epilog=EPILOG)
    p.add_argument("--out", metavar="DIR", help="where to write the FMUs (default: build/fmus)")
    p.add_argument("--force", action="store_true", help="rebuild even if the cache is up to date")
    p.add_argument("--native", action="store_true",
                   help="build the native C FMUs (NativePviPlant, NativeTdc) with gcc instead (docs/native.md)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="FMI version of the native FMUs (default 2; 3 writes FMI 3.0 ones, into build/fmus/fmi3)")
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("run", help="run a scenario's cases, write CSVs, metrics.json and figures",
                       epilog=EPILOG)
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<scenario name>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. experiment.stop=2 (repeatable)")
    p.add_argument("--case", action="append", default=[], metavar="NAME", help="run only this case (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no line per case (the table stays)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--scenario", dest="scenario_file", metavar="FILE",
                   help="for an .ssp: take disturbances, experiment, record, limits, analysis from this YAML")
    p.add_argument("--step-timeout", type=float, default=None, metavar="SECONDS",
                   help="abort (exit 1, partial results written) when one step takes longer; "
                        "overrides experiment.step_timeout")
    p.add_argument("--engine", choices=engines.names(), default="ours",
                   help="master: ours (default) or OSP libcosim (Jacobi only; docs/master.md)")
    p.add_argument("--format", metavar="LIST", help="result files, any of csv,mat,mf4,parquet "
                   "(default: the scenario's record.formats, else csv; docs/scenarios.md)")
    p.add_argument("--fmu-log", action="store_true",
                   help="switch every FMU's logging on (default: the scenario's fmu_logging, else off)")
    p.set_defaults(func=_cmd_run)

    from pvi_cosim.app.info_cmd import add_parser as add_info
    from pvi_cosim.app.simulate_cmd import add_parser as add_simulate

    add_simulate(sub, EPILOG)
    add_info(sub, EPILOG)

    for name, func, what, default in (
            ("export-ssp", _cmd_export_ssp, "write one case as an SSP 1.0 archive (docs/ssp.md)", "system.ssp"),
            ("export-fmu", _cmd_export_fmu, "pack one case's closed loop into one FMI 2.0 FMU (docs/ssp.md)",
             "closed_loop.fmu")):
        p = sub.add_parser(name, help=what, epilog=EPILOG)
        p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file")
        p.add_argument("--case", metavar="NAME", help="the case to export (needed when there are several)")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario value")
        p.add_argument("-o", "--output", default=default, metavar="FILE", help=f"output file (default: {default})")
        if name == "export-ssp":
            p.add_argument("--self-contained", action="store_true",
                           help="put the disturbance signals into the archive as a signal-source FMU: "
                                "no system inputs, any SSP tool runs the experiment (docs/ssp.md)")
        else:
            p.add_argument("--native", action="store_true",
                           help="refuse FMUs that need Python: the closed loop is one Python-free FMU (docs/ssp.md)")
        p.set_defaults(func=func)

    for name, (module, text) in PASSTHROUGH.items():
        p = sub.add_parser(name, help=text, epilog=EPILOG, add_help=False)
        p.add_argument("rest", nargs=argparse.REMAINDER, help=f"options; see `pvi-cosim {name} --help`")
        p.set_defaults(func=_passthrough(module))

    p = sub.add_parser("sweep", help="run a parameter grid / Monte Carlo study on dask (docs/sweeps.md)",
                       epilog=EPILOG)
    p.add_argument("sweep", metavar="SWEEP", help="sweep YAML file")
    p.add_argument("--scheduler", metavar="ADDRESS", help="use a running dask cluster (default: a local one)")
    p.add_argument("--connect-timeout", type=float, default=30.0, metavar="SECONDS",
                   help="give up connecting to --scheduler after this long (default: 30)")
    for flag, what in (("--tls-ca-file", "the cluster's CA certificate (PEM)"),
                       ("--tls-cert", "this client's certificate (PEM; may hold the key too)"),
                       ("--tls-key", "this client's private key (PEM)")):
        p.add_argument(flag, metavar="FILE", help=f"with --scheduler tls://...: {what}")
    p.add_argument("--dashboard", action="store_true",
                   help="start the local cluster's dask dashboard on 127.0.0.1 (off by default)")
    p.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: one per core)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/sweeps/<sweep name>)")
    p.add_argument("--keep-series", action="store_true", help="also write each run's time series CSV")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("bench", help="time our master against libcosim, fmpy's SSP master and a plain loop "
                       "(docs/performance.md)", epilog=EPILOG)
    p.add_argument("--quick", action="store_true", help="2 s instead of 10 s simulated; no seismic, no 1000 s run")
    p.add_argument("--stop", type=float, metavar="S", help="simulated seconds per row (overrides --quick's 2 s)")
    p.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    from pvi_cosim.io.run_record import set_command_line

    set_command_line(["pvi-cosim", *argv])  # what run.json records
    parser = build_parser()
    if argv[:1] and argv[0] in PASSTHROUGH:
        # These have their own argparse; hand them every option unchanged (argparse.REMAINDER would not).
        args = argparse.Namespace(func=_passthrough(PASSTHROUGH[argv[0]][0]), rest=argv[1:])
    else:
        args = parser.parse_args(argv)
    import numpy as np

    from pvi_cosim.core import interrupts

    # The whole command under one SIGINT/SIGTERM handler (pvi_cosim.core.interrupts); numpy's
    # floating-point warnings off: every result that matters is checked for finiteness and
    # refused with its key, and a RuntimeWarning before that line only confuses it.
    with interrupts.installed() as flag, np.errstate(all="ignore"):
        try:
            rc = args.func(args)
        except PviCosimError as exc:
            if flag.set:  # e.g. a write the signal cut short; the interruption is what happened
                print(f"pvi-cosim: interrupted{flag.by} ({exc})", file=sys.stderr)
                return EXIT_INTERRUPTED
            print(f"pvi-cosim: error: {exc}", file=sys.stderr)
            return exc.exit_code
        except KeyboardInterrupt:
            print(f"pvi-cosim: interrupted{flag.by}", file=sys.stderr)
            return EXIT_INTERRUPTED
        except BrokenPipeError:
            return EXIT_OK
        if flag.set and rc != EXIT_INTERRUPTED:
            # A signal held back until the work was done (never swallowed): report it all the same.
            print(f"pvi-cosim: interrupted{flag.by} (the command had finished its work)", file=sys.stderr)
            return EXIT_INTERRUPTED
        return rc


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["main", "build_parser", "EXIT_BAD_INPUT", "EXIT_SIMULATION_FAILED"]
