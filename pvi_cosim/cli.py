"""`pvi-cosim` command line.

Exit codes: 0 ok; 1 simulation failure (an FMU error, an unstable run); 2 bad input (scenario,
option, missing file); 130 interrupted (Ctrl-C; results computed so far are written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_SIMULATION_FAILED, PviCosimError

EPILOG = "exit codes: 0 ok, 1 simulation failure, 2 bad input, 130 interrupted"


def _cmd_build(args: argparse.Namespace) -> int:
    from .build import build_all

    for name, path in build_all(Path(args.out) if args.out else None, force=args.force).items():
        print(f"{name}: {path}")
    return EXIT_OK


def _cmd_run(args: argparse.Namespace) -> int:
    from .runner import run_scenario
    from .scenario import Scenario
    from .summary import print_summary

    scenario = Scenario.load(Path(args.scenario), args.set)
    out_dir = Path(args.out) if args.out else Path("results") / scenario.name
    cases = args.case or None
    run = run_scenario(scenario, out_dir, cases=cases, progress=not args.quiet, plots=not args.no_plots,
                       engine=args.engine)
    print_summary(run)
    status = run.status
    if status == "interrupted":
        return EXIT_INTERRUPTED
    return EXIT_OK if status == "ok" else EXIT_SIMULATION_FAILED


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .calibrate import main as calibrate_main

    return calibrate_main(args.rest)


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench
    from .errors import BadInput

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
    p.set_defaults(func=_cmd_build)

    p = sub.add_parser("run", help="run a scenario's cases, write CSVs, metrics.json and figures",
                       epilog=EPILOG)
    p.add_argument("scenario", metavar="SCENARIO", help="scenario YAML file")
    p.add_argument("--out", metavar="DIR", help="output folder (default: results/<scenario name>)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. experiment.stop=2 (repeatable)")
    p.add_argument("--case", action="append", default=[], metavar="NAME", help="run only this case (repeatable)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--engine", choices=["ours", "libcosim"], default="ours",
                   help="master: ours (default) or OSP libcosim (Jacobi only; docs/master.md)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("bench", help="time our master against libcosim, fmpy's SSP master and a plain loop "
                       "(docs/performance.md)", epilog=EPILOG)
    p.add_argument("--quick", action="store_true", help="2 s instead of 10 s simulated; no seismic, no 1000 s run")
    p.add_argument("--stop", type=float, metavar="S", help="simulated seconds per row (overrides --quick's 2 s)")
    p.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("calibrate", help="fit the diaphragm to the paper's passive figures (docs/calibration.md)",
                       epilog=EPILOG, add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER, help="options of the fit; see `pvi-cosim calibrate --help`")
    p.set_defaults(func=_cmd_calibrate)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    if argv[:1] == ["calibrate"]:
        # The fit has its own argparse; hand it every option unchanged (argparse.REMAINDER would not).
        args = argparse.Namespace(func=_cmd_calibrate, rest=argv[1:])
    else:
        args = parser.parse_args(argv)
    try:
        return args.func(args)
    except PviCosimError as exc:
        print(f"pvi-cosim: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("pvi-cosim: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["main", "build_parser", "EXIT_BAD_INPUT", "EXIT_SIMULATION_FAILED"]
