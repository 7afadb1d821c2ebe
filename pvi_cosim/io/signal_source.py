"""The signal-source FMU of a self-contained SSP archive: our native PviSignalSource
(fmus/native/signal_source.c) with one case's disturbance signals in resources/signals.csv.

It replays them with the `table` semantics (linear between rows, repeated time = discontinuity, end
values held) and outputs, at communication point t, the signals at t. Connected to the plant, it
feeds step k with signal[k] in a Jacobi master (the plant reads it from the previous communication
point) and, placed last in a Gauss-Seidel order, in our `sampled` loop too: both as our own master
feeds its signals, so any SSP tool reproduces the experiment without our scenario.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

#: Scenario signal -> output of the source FMU (the SSP system connector names of a plain export).
OUTPUTS = {"force": "F_d", "base_displacement": "x_base", "base_velocity": "v_base", "base_acceleration": "a_base"}
#: What the source's modelDescription declares, in value-reference order.
UNITS = {"F_d": "N", "x_base": "m", "v_base": "m/s", "a_base": "m/s2"}


def signals_csv(time: np.ndarray, signals: dict[str, np.ndarray]) -> bytes:
    """resources/signals.csv: time and the four outputs (0 where the case has no such signal), 17 digits."""
    columns = [np.asarray(signals.get(name, np.zeros(len(time))), dtype=np.float64) for name in OUTPUTS]
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack([time, *columns]), delimiter=",", fmt="%.17g",
               header=",".join(["time", *OUTPUTS.values()]), comments="")
    return buf.getvalue().encode()


def write_signal_source(out: Path, time: np.ndarray, signals: dict[str, np.ndarray]) -> Path:
    """A copy of the built PviSignalSource FMU at `out`, with `signals` (scenario signal names) on `time`."""
    from pvi_cosim.toolchain.native import SIGNAL_SOURCE, build_native_fmu

    built = build_native_fmu(SIGNAL_SOURCE.name)
    out = Path(out)
    with zipfile.ZipFile(built) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item))
        dst.writestr("resources/signals.csv", signals_csv(time, signals))
    return out
