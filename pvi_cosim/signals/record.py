"""The `record` disturbance kind: a measured ground acceleration in CSV, MAT, MF4 or Parquet."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.core.units import UNITS
from pvi_cosim.signals.measurements import READERS
from pvi_cosim.signals.sources import CsvRecord


@dataclass
class Record(CsvRecord):
    """Ground acceleration from a measured record: CSV as `CsvRecord`, or a MAT (result layout or a
    named time vector), MF4 or Parquet file (by extension) whose channel `accel_column` is read by
    name, with the file's own time; then filtered, resampled and integrated as `CsvRecord` does.

    A channel with a unit must be an acceleration, and `scale` must turn it into m/s2 (1 for m/s2,
    9.80665 for g): a record in g with the default scale is refused, not silently 9.8x too small."""

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        suffix = Path(self.path).suffix.lower()
        if suffix == ".csv":
            return super().read()
        if suffix not in READERS:
            raise ValueError(f"{self.path}: not a record format (.csv, {', '.join(READERS)})")
        if not isinstance(self.accel_column, str):
            raise ValueError(f"{self.path}: accel_column: name the channel (a {suffix} file has no column order)")
        try:
            table = READERS[suffix](Path(self.path), [self.accel_column])
        except BadInput as exc:
            raise ValueError(str(exc)) from None
        time, acc = table.time, table.columns[self.accel_column]
        unit = table.units.get(self.accel_column)
        if unit is not None:
            spec = UNITS.get(unit)
            if spec is None or {k: v for k, v in spec.items() if k != "factor"} != UNITS["m/s2"]:
                raise ValueError(f"{self.path}: {self.accel_column}: recorded in {unit!r}, not an acceleration unit "
                                 "we know (the base_acceleration input is in m/s2)")
            factor = spec.get("factor", 1.0)
            if not math.isclose(self.scale, factor, rel_tol=1e-12):
                raise ValueError(f"{self.path}: {self.accel_column}: recorded in {unit!r}; scale must be {factor:g} "
                                 f"to give m/s2, not {self.scale:g}")
        if len(time) < 4:
            raise ValueError(f"{self.path}: {self.accel_column}: need at least 4 samples")
        if np.any(np.diff(time) <= 0):
            i = int(np.flatnonzero(np.diff(time) <= 0)[0]) + 1
            raise ValueError(f"{self.path}: time: repeated at sample {i} ({time[i]:.17g} s); a ground record's "
                             "spline needs strictly increasing time")
        return time, acc * self.scale
