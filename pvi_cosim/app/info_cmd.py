"""`pvi-cosim info FMU`: what an FMU is, as `fmpy info` tells it, before it goes into a scenario.

Everything comes from fmpy (`read_model_description` through pvi_cosim.fmi.fmu.read_description,
which checks the archive first; `supported_platforms`): the FMI version, the interfaces, the
platforms with binaries, the generation tool, the default experiment, and the variables with their
causality, type, unit and start value. Any FMI version and interface is shown, also one pvi-cosim
cannot run (a Model Exchange-only FMU), so a user learns why before writing the scenario.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from fmpy import supported_platforms

from pvi_cosim.core.errors import EXIT_OK, BadInput
from pvi_cosim.fmi.fmu import read_description

CAUSALITIES = ("parameter", "calculatedParameter", "structuralParameter", "input", "output", "local",
               "independent")


def add_parser(sub: Any, epilog: str) -> None:
    p = sub.add_parser("info", help="describe an FMU: FMI version, interfaces, platforms, default experiment, "
                       "variables (as fmpy info)", epilog=epilog)
    p.add_argument("fmu", metavar="FMU", help="the .fmu file")
    p.add_argument("--causality", metavar="LIST",
                   help=f"only variables of these comma-separated causalities ({', '.join(CAUSALITIES)}); "
                   "default: all")
    p.set_defaults(func=run)


def _interfaces(md: Any) -> list[str]:
    names = (("coSimulation", "Co-Simulation"), ("modelExchange", "Model Exchange"),
             ("scheduledExecution", "Scheduled Execution"))
    return [label for attr, label in names if getattr(md, attr, None) is not None]


def _variable_type(v: Any) -> str:
    if v.declaredType is not None and v.type == "Enumeration":
        return f"Enumeration ({v.declaredType.name})"
    return v.type + (f"[{'x'.join(str(d.start) for d in v.dimensions)}]" if getattr(v, "dimensions", None) else "")


def _unit(v: Any) -> str:
    unit = v.unit if v.unit is not None else (v.declaredType.unit if v.declaredType is not None else None)
    return unit or ""


def _table(rows: list[list[str]]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return ["  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]


def describe(path: Path, causalities: list[str] | None = None) -> list[str]:
    """The lines `pvi-cosim info` prints for the FMU at `path`."""
    md = read_description(path)
    ids = sorted({x.modelIdentifier for x in (md.coSimulation, md.modelExchange,
                                               getattr(md, "scheduledExecution", None)) if x is not None})
    lines = [f"{path.name}", ""]
    rows = [["FMI version", md.fmiVersion], ["Model name", md.modelName or ""],
            ["Model identifier", ", ".join(ids)], ["Description", md.description or ""],
            ["Interfaces", ", ".join(_interfaces(md)) or "none"],
            ["Platforms", ", ".join(supported_platforms(str(path))) or "none (no binaries, no sources)"],
            ["Generation tool", md.generationTool or ""], ["Generated", md.generationDateAndTime or ""],
            ["Continuous states", str(md.numberOfContinuousStates)],
            ["Event indicators", str(md.numberOfEventIndicators)], ["Variables", str(len(md.modelVariables))]]
    lines += _table([[label, value or "-"] for label, value in rows])
    de = md.defaultExperiment
    lines += ["", "Default experiment", ""]
    if de is None:
        lines.append("  none")
    else:
        lines += _table([[label, str(getattr(de, attr)) if getattr(de, attr) not in (None, "") else "-"]
                         for label, attr in (("start time", "startTime"), ("stop time", "stopTime"),
                                             ("tolerance", "tolerance"), ("step size", "stepSize"))])
    chosen = [v for v in md.modelVariables if causalities is None or v.causality in causalities]
    lines += ["", f"Variables ({', '.join(causalities) if causalities else 'all'}: {len(chosen)})", ""]
    if chosen:
        lines += _table([["name", "causality", "variability", "type", "unit", "start", "description"]]
                        + [[v.name, v.causality, v.variability, _variable_type(v), _unit(v),
                            "" if v.start is None else str(v.start), v.description or ""] for v in chosen])
    return lines


def run(args: argparse.Namespace) -> int:
    causalities = None
    if args.causality is not None:
        causalities = [c.strip() for c in args.causality.split(",") if c.strip()]
        unknown = [c for c in causalities if c not in CAUSALITIES]
        if unknown or not causalities:
            raise BadInput(f"--causality: {', '.join(unknown) or 'empty'}: not a causality "
                           f"({', '.join(CAUSALITIES)})")
    print("\n".join(describe(Path(args.fmu), causalities)))
    return EXIT_OK
