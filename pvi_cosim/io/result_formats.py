"""A case's result in the formats the neighbouring tools read: the Dymola/OpenModelica MAT layout
(OMEdit, Dymola, MATLAB), ASAM MDF 4 (ControlDesk, CANape, asammdf) and Parquet (pandas, Arrow).

Every file holds exactly the float64 samples of the case CSV (which is written with 17 significant
digits, so it round-trips too); units, descriptions and causalities come from the FMUs' model
descriptions. Each writer goes through the project's atomic writer (temporary name, fsync, rename).
"""

from __future__ import annotations

import io
import unicodedata
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.io.atomic import atomic_write

#: Result formats by name (`--format`, `record.formats`); csv is the default.
FORMATS = ("csv", "mat", "mf4", "parquet")

#: Units of the disturbance signal columns (they are the scenario's, not an FMU's).
SIGNAL_UNITS = {"force": "N", "base_displacement": "m", "base_velocity": "m/s", "base_acceleration": "m/s2"}


@dataclass(frozen=True)
class Column:
    """What a result column is: where it comes from and in which unit."""

    name: str
    unit: str | None
    description: str
    component: str | None  # None for a disturbance signal of the scenario
    variable: str
    causality: str

    def comment(self) -> str:
        """One line for the MF4 channel comment: component, variable, causality, description."""
        where = f"component={self.component} " if self.component else "scenario signal "
        text = f"{where}variable={self.variable} causality={self.causality}"
        return f"{text}: {self.description}" if self.description else text


def parse_formats(text: str | Iterable[str], where: str = "--format") -> tuple[str, ...]:
    """`"csv,mat"` or a list of names -> the formats in canonical order; BadInput for an unknown one."""
    names = [n.strip().lower() for n in (text.split(",") if isinstance(text, str) else text)]
    names = [n for n in names if n]
    for n in names:
        if n not in FORMATS:
            raise BadInput(f"{where}: {n!r} is not a result format ({', '.join(FORMATS)})")
    if not names:
        raise BadInput(f"{where}: name at least one result format ({', '.join(FORMATS)})")
    return tuple(f for f in FORMATS if f in names)


def describe_columns(system: Any, names: Iterable[str]) -> list[Column]:
    """Column descriptions of `names` ("component.variable" or a signal name) from `system`'s FMUs."""
    from pvi_cosim.fmi.checks import fmu_info

    out = []
    for name in names:
        comp, dot, var = name.partition(".")
        if not dot:
            out.append(Column(name, SIGNAL_UNITS.get(name), f"disturbance signal {name} of the scenario",
                              None, name, "input"))
            continue
        try:
            v = fmu_info(system.component(comp).fmu).variables.get(var)
        except KeyError:  # not a component: a table disturbance's signal `<table>.<column>`
            out.append(Column(name, None, f"signal {name} of the scenario's disturbances", None, name, "input"))
            continue
        out.append(Column(name, getattr(v, "unit", None) or None, (getattr(v, "description", "") or "").strip(),
                          comp, var, getattr(v, "causality", "") or "local"))
    return out


def _atomic(path: Path, write: Any) -> Path:
    return atomic_write(path, write, binary=True)


def _latin1(text: str) -> str:
    """MAT v4 text is Latin-1: accents are split off (M̄ -> M), anything else outside it becomes '?'."""
    plain = "".join(ch for ch in unicodedata.normalize("NFKD", text) if not unicodedata.combining(ch))
    return plain.encode("latin-1", "replace").decode("latin-1")


def _char_matrix(texts: list[str]) -> np.ndarray:
    """Strings as the layout's transposed char matrix: one string per column, blank-padded."""
    texts = [_latin1(t) for t in texts]
    width = max(1, *(len(t) for t in texts))
    return np.ascontiguousarray(np.array([list(t.ljust(width)) for t in texts], dtype="U1").T)


def mat_layout(time: np.ndarray, columns: dict[str, np.ndarray], info: list[Column],
               parameters: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """The variables of a Dymola/OpenModelica result file ("Atrajectory" 1.1, binTrans).

    data_1 holds what is constant over the run (time's first/last value, then `parameters`),
    data_2 the trajectories, one row per variable (transposed layout). dataInfo's rows: which data
    matrix (0 for the abscissa time), the 1-based row in it, interpolation 0 (linear) and
    extrapolation -1 (undefined outside the time range), as OpenModelica writes them."""
    params = dict(parameters or {})
    t = np.asarray(time, dtype=np.float64)
    span = [float(t[0]), float(t[-1])] if len(t) else [0.0, 0.0]
    names = ["time", *columns, *params]
    descs = ["Time [s]"] + [f"{c.description or c.name}{f' [{c.unit}]' if c.unit else ''}" for c in info]
    descs += [f"parameter {p}" for p in params]
    data_info = [[0, 1, 0, -1]] + [[2, i + 2, 0, -1] for i in range(len(columns))]
    data_info += [[1, i + 2, 0, -1] for i in range(len(params))]
    data_1 = np.array([span] + [[float(v), float(v)] for v in params.values()], dtype=np.float64)
    data_2 = np.vstack([t, *(np.asarray(v, dtype=np.float64) for v in columns.values())])
    return {
        "Aclass": _char_matrix(["Atrajectory", "1.1", "", "binTrans"]).T.copy(),
        "name": _char_matrix(names),
        "description": _char_matrix(descs),
        "dataInfo": np.ascontiguousarray(np.array(data_info, dtype=np.int32).T),
        "data_1": data_1,  # rows are variables: already the transposed layout
        "data_2": np.ascontiguousarray(data_2),
    }


def write_mat(path: Path, time: np.ndarray, columns: dict[str, np.ndarray], info: list[Column],
              parameters: dict[str, float] | None = None) -> Path:
    """`<case>.mat` in the result layout (MAT v4, the version Dymola and OpenModelica write)."""
    import scipy.io

    doc = mat_layout(time, columns, info, parameters)
    return _atomic(Path(path), lambda fh: scipy.io.savemat(fh, doc, format="4"))


def _typed(values: np.ndarray) -> np.ndarray:
    """Integers stay integers and Booleans 0/1 (as the CSV writes them); everything else float64."""
    v = np.asarray(values)
    if v.dtype.kind == "b":
        return v.astype(np.uint8)
    return v if v.dtype.kind in "iu" else v.astype(np.float64)


def write_parquet(path: Path, time: np.ndarray, columns: dict[str, np.ndarray], info: list[Column],
                  case: str) -> Path:
    """`<case>.parquet`: one table, column `time` then the result columns, units in the field metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = [pa.field("time", pa.float64(), metadata={"unit": "s", "description": "time of the master"})]
    for c in info:
        meta = {"unit": c.unit or "", "description": c.description, "variable": c.variable,
                "causality": c.causality, "component": c.component or ""}
        fields.append(pa.field(c.name, pa.from_numpy_dtype(_typed(columns[c.name]).dtype), metadata=meta))
    schema = pa.schema(fields, metadata={"case": case, "written_by": "pvi-cosim"})
    table = pa.Table.from_arrays([pa.array(np.asarray(time, dtype=np.float64)),
                                  *(pa.array(_typed(v)) for v in columns.values())],
                                 schema=schema)
    return _atomic(Path(path), lambda fh: pq.write_table(table, fh))


def write_mf4(path: Path, cases: list[tuple[str, np.ndarray, dict[str, np.ndarray], list[Column]]]) -> Path:
    """One MDF 4.10 file, one channel group per case (named after it), time as its master channel."""
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    for case, time, columns, info in cases:
        t = np.asarray(time, dtype=np.float64)
        signals = [Signal(_typed(v), t, unit=c.unit or "", name=c.name, comment=c.comment())
                   for c, v in zip(info, columns.values(), strict=True)]
        mdf.append(signals, acq_name=case, comment=f"pvi-cosim case {case}")
    try:
        # asammdf takes a file object for its `name`, which os.fdopen's is not: save to memory first.
        buf = io.BytesIO()
        mdf.save(buf)
    finally:
        mdf.close()
    return _atomic(Path(path), lambda fh: fh.write(buf.getbuffer()))


def case_parameters(system: Any) -> dict[str, float]:
    """The numeric parameters the case sets, "component.variable" -> value (for the MAT file's data_1)."""
    out: dict[str, float] = {}
    for comp in system.components:
        for name, value in comp.parameters.items():
            if isinstance(value, bool | int | float):
                out[f"{comp.name}.{name}"] = float(value)
    return out


class ResultFiles:
    """Writes each finished case in the formats other than CSV: `<case>.mat`, `<case>.parquet`, and
    `<scenario>.mf4` with one channel group per case so far (rewritten atomically after each case)."""

    def __init__(self, out_dir: Path, scenario: str, formats: Iterable[str]) -> None:
        self.out_dir = Path(out_dir)
        self.scenario = scenario
        self.formats = tuple(formats)
        self._mf4: list[tuple[str, np.ndarray, dict[str, np.ndarray], list[Column]]] = []

    def write(self, case: str, time: np.ndarray, columns: dict[str, np.ndarray], system: Any) -> list[Path]:
        info = describe_columns(system, columns)
        paths = []
        if "mat" in self.formats:
            paths.append(write_mat(self.out_dir / f"{case}.mat", time, columns, info, case_parameters(system)))
        if "parquet" in self.formats:
            paths.append(write_parquet(self.out_dir / f"{case}.parquet", time, columns, info, case))
        if "mf4" in self.formats:
            self._mf4 = [c for c in self._mf4 if c[0] != case] + [(case, time, columns, info)]
            paths.append(write_mf4(self.out_dir / f"{self.scenario}.mf4", self._mf4))
        return paths


def write_files(out: Path, formats: Iterable[str], case: str, time: np.ndarray, columns: dict[str, np.ndarray],
                info: list[Column]) -> list[Path]:
    """One result in each of `formats`, named `out` with the format's suffix (`pvi-cosim simulate`)."""
    from pvi_cosim.core.results import RunResult
    from pvi_cosim.io.atomic import write_csv

    out = Path(out)
    paths = []
    for fmt in formats:
        path = out.with_suffix(f".{fmt}")
        if fmt == "csv":
            paths.append(write_csv(path, RunResult(time=time, columns=columns)))
        elif fmt == "mat":
            paths.append(write_mat(path, time, columns, info))
        elif fmt == "mf4":
            paths.append(write_mf4(path, [(case, time, columns, info)]))
        else:
            paths.append(write_parquet(path, time, columns, info, case))
    return paths
