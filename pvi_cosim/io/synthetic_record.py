"""`python -m pvi_cosim.io.synthetic_record`: a synthetic "measured" ground record as a rig would
write it (ASAM MDF 4), made from a seeded scenario's ground motion. Not a measurement.

The scenario's base acceleration on its own grid (seeded, so the same file every time) is
decimated like a DAQ's anti-aliasing front end (scipy.signal.decimate, FIR, zero phase) to
`--rate`, stored as float32 with its unit, next to a channel the scenarios do not use (the rig's
"temperature"), so that reading it exercises resampling, units and channel selection.
"""

from __future__ import annotations

import argparse
import io
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from pvi_cosim.core.errors import PviCosimError
from pvi_cosim.io.atomic import atomic_write

COMMAND = "python -m pvi_cosim.io.synthetic_record"


def ground_acceleration(scenario_path: Path) -> tuple[np.ndarray, np.ndarray, str]:
    """The scenario's base acceleration on its grid, and a description of where it came from."""
    from pvi_cosim.scenario.prepare import signal_grid
    from pvi_cosim.scenario.schema import Scenario
    from pvi_cosim.signals import disturbances

    scenario = Scenario.load(scenario_path, [])
    m = scenario.model
    sources = disturbances.build_sources(m.disturbances, scenario.where, scenario.path.parent)
    grid = signal_grid(scenario)
    acc = disturbances.evaluate(sources, grid, scenario.where)["base_acceleration"]
    kinds = ", ".join(f"{name}: {spec['kind']} seed {spec.get('seed', '-')}" for name, spec in m.disturbances.items())
    return grid, acc, f"{scenario_path.name} ({kinds})"


def write_record(out: Path, scenario_path: Path, rate: float) -> Path:
    from asammdf import MDF, Signal
    from scipy import signal as sp_signal

    grid, acc, origin = ground_acceleration(scenario_path)
    factor = round(1.0 / ((grid[1] - grid[0]) * rate))
    if factor < 1 or abs(factor * (grid[1] - grid[0]) * rate - 1.0) > 1e-9:
        raise PviCosimError(f"--rate: {rate:g} Hz is not the grid rate divided by a whole number")
    a = sp_signal.decimate(acc, factor, ftype="fir", zero_phase=True).astype(np.float32) if factor > 1 else \
        acc.astype(np.float32)
    t = grid[::factor][: len(a)]
    rng = np.random.default_rng(20261215)  # the unused channel's wander: seeded, so the file is reproducible
    temperature = (296.0 + 0.2 * np.sin(2 * np.pi * t / 600.0) + 0.01 * rng.standard_normal(len(t))).astype(np.float32)
    note = (f"SYNTHETIC record, not a measurement: the base acceleration of {origin}, decimated to {rate:g} Hz "
            f"(FIR anti-aliasing, zero phase) and stored as float32; written by `{COMMAND}`")
    mdf = MDF(version="4.10")
    mdf.header.comment = note
    # A fixed recording start: the samples and the header are the same on every run (only asammdf's
    # file-history block carries the time the file was written).
    mdf.header.start_time = datetime(2026, 12, 14, tzinfo=timezone.utc)
    mdf.append([Signal(a, t, unit="m/s2", name="ground.acc", comment=f"floor acceleration at the isolator. {note}"),
                Signal(temperature, t, unit="K", name="rig.temperature", comment="laboratory air (synthetic)")],
               acq_name="rig", comment=note)
    buf = io.BytesIO()
    mdf.save(buf, compression=2)  # transposed deflate (MDF 4.10 DZ blocks)
    mdf.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(out, lambda fh: fh.write(buf.getbuffer()), binary=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    p.add_argument("scenario", type=Path, help="scenario whose (seeded) ground motion is recorded")
    p.add_argument("-o", "--output", type=Path, required=True, help="the .mf4 file to write")
    p.add_argument("--rate", type=float, default=500.0, help="sample rate of the record [Hz] (default 500)")
    args = p.parse_args(argv)
    try:
        print(write_record(args.output, args.scenario, args.rate))
    except PviCosimError as exc:
        print(f"{COMMAND}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
