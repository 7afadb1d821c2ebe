"""The `table` disturbance kind: columns of a file (CSV, MAT, ... see `tables.load_table`) as signals.

A table disturbance `d` offers one signal per column, named `d.<column>`; `inputs:` routes it to an
FMU input (`inputs: {d.column: component.variable}`). On the grid each signal is sampled with the
FMI cross-check conventions: Real inputs are interpolated linearly (or held, with `interpolation:
hold` for the whole table or `columns: {name: hold}` for one column; a Real input of discrete
variability is held, as fmpy does), Integer, Boolean and Enumeration inputs are held; a repeated
time stamp is a discontinuity; outside the table the end values hold.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from pvi_cosim.core import si_units
from pvi_cosim.core.errors import BadInput
from pvi_cosim.fmi.fmu import Variable
from pvi_cosim.signals.measurements import available_columns  # also registers the MAT-layout, MF4, Parquet readers
from pvi_cosim.signals.tables import Table, check_fits, load_table

Interpolation = Literal["linear", "hold"]


@dataclass
class TableSource:
    """A table file; `interpolation` for its Real columns, `columns` per-column exceptions."""

    path: str
    interpolation: Interpolation = "linear"
    columns: dict[str, Interpolation] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._tables: dict[tuple[str, ...] | None, Table] = {}

    @property
    def table(self) -> Table:
        """The checked table with every column, read once."""
        return self.table_of(None)

    def names(self) -> list[str] | None:
        """The file's columns from its metadata (MF4, Parquet; read once), else None (read whole)."""
        if not hasattr(self, "_names"):
            self._names = available_columns(Path(self.path))
        return self._names

    def table_of(self, columns: Sequence[str] | None) -> Table:
        """The checked table with `columns` only (None: all), read once per set: an MF4 or Parquet
        file of a rig run holds many channels, and only those the scenario routes are read."""
        key = None if columns is None else tuple(sorted(set(columns)))
        if key not in self._tables:
            self._tables[key] = load_table(self.path, None if key is None else list(key))
        return self._tables[key]


def check_table(source: TableSource, key: str) -> None:
    """Read the table up front so that a bad file is refused before any FMU is instantiated."""
    try:
        # MF4 and Parquet: the channel list from the metadata now, the routed channels' samples
        # (checked as every table is) when the signals are made, still before any FMU runs.
        names = source.names()
        if names is None:
            names = list(source.table.columns)
    except BadInput as exc:
        raise BadInput(f"{key}: {exc}") from None
    base = key.removesuffix(".path")
    for name in source.columns:
        if name not in names:
            raise BadInput(f"{base}.columns.{name}: {source.path} has no column {name!r} "
                           f"(columns: {', '.join(names)})")


def hold_for(source: TableSource, column: str, target: Variable) -> bool:
    """Whether `column` is held (True) or interpolated linearly when it drives `target`."""
    if target.fmi.kind != "float":
        return True
    if column in source.columns:
        return source.columns[column] == "hold"
    if source.interpolation == "hold":
        return True
    return target.variability == "discrete"


def table_signals(sources: Mapping[str, object], routes: Mapping[str, list[tuple[str, Variable]]],
                  grid: np.ndarray, where: str,
                  units: Mapping[str, Mapping[str, si_units.SiUnit]] | None = None) -> dict[str, np.ndarray]:
    """The samples on `grid` of each routed table signal `d.column`.

    `routes` maps a signal name to the (key, variable) pairs it drives; the first decides how it is
    sampled, every one must accept its values (a value that does not fit is refused naming file,
    row and column) and, when the column's header gives a unit, its unit (`units`: the driven FMU's
    UnitDefinitions by key). Names that are not `<table disturbance>.<column>` are left alone.
    """
    out: dict[str, np.ndarray] = {}
    used: dict[str, set[str]] = {}
    for name in routes:
        dist, sep, column = name.partition(".")
        if sep and isinstance(sources.get(dist), TableSource):
            used.setdefault(dist, set()).add(column)
    for name, targets in routes.items():
        dist, sep, column = name.partition(".")
        source = sources.get(dist)
        if not sep or not isinstance(source, TableSource):
            continue
        have = source.names()
        if have is not None and column not in have:
            raise BadInput(f"{where}: inputs.{name}: {source.path} has no column {column!r} "
                           f"(columns: {', '.join(have)})")
        try:
            table = source.table_of(sorted(used[dist])) if have is not None else source.table
        except BadInput as exc:
            raise BadInput(f"{where}: inputs.{name}: {exc}") from None
        if column not in table.columns:
            raise BadInput(f"{where}: inputs.{name}: {source.path} has no column {column!r} "
                           f"(columns: {', '.join(table.columns)})")
        for key, var in targets:
            try:
                check_fits(table, column, var.type, key)
            except BadInput as exc:
                raise BadInput(f"{where}: inputs.{name}: {exc}") from None
            unit = table.units.get(column)
            match = si_units.compare(unit, var.unit, None, (units or {}).get(key))
            if match.kind in ("factor", "offset", "mismatch"):
                raise BadInput(f"{where}: inputs.{name}: column {column!r} of {source.path} is in {unit}, {key} in "
                               f"{var.unit} ({match.detail}); write the column in {var.unit}")
        out[name] = table.sample(column, grid, hold=hold_for(source, column, targets[0][1]))
    return out
