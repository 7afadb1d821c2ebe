"""The limits every input is held to, in one place (docs/reliability.md lists them with their tests).

- the number rule: a number from any source (YAML, `--set`, an SSP value, a CSV table, a sweep) is
  finite and within +-MAX_MAGNITUDE, or it is refused with the key that holds it;
- the name rule: a name that becomes a path component (scenario, case, component, sweep,
  disturbance, SSP system) is letters, digits, `_`, `-` and inner dots, so never `.`, `..`, a
  separator or a control character;
- the caps on archives, XML members, CSV tables and nesting depth.
"""

from __future__ import annotations

import math
import re
from typing import Any

#: Largest magnitude of any number we read. Nothing in a PVI scenario comes near it (the largest
#: shipped value is the chamber-pressure limit, 2e6 Pa); beyond it a value is a typo or a unit slip,
#: and it could overflow inside an FMU or a step count instead of failing here with its key.
MAX_MAGNITUDE = 1e15
#: Deepest nesting of a scenario, a sweep or a `--set` key path (a scenario needs 6).
MAX_DEPTH = 64
#: Total unpacked bytes and member count of one archive (FMU, SSP, container). The built-in FMUs
#: unpack to under 1 MB, vendor FMUs with solver libraries to tens of MB.
MAX_UNPACKED_BYTES = 1 << 30
MAX_ARCHIVE_MEMBERS = 10_000
#: Largest modelDescription.xml, SystemStructure.ssd or .ssv read (parsed in memory, twice its size).
MAX_XML_BYTES = 64 << 20
#: Largest CSV record (a 260 s record at 10 kHz is 5 MB) and its largest field.
MAX_CSV_BYTES = 256 << 20
MAX_CSV_FIELD = 128 << 10  # Python's csv module's own default, named here

_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]*")


def name_problem(value: object) -> str | None:
    """Why `value` may not name a file or folder, or None when it may."""
    if not isinstance(value, str) or not _NAME.fullmatch(value) or len(value) > 128:
        return (f"{value!r} may hold only letters, digits, '_', '-' and '.' (not first), at most 128 "
                "characters: it names files and folders")
    return None


def number_problem(value: Any) -> str | None:
    """Why the number `value` is refused (non-finite, beyond +-MAX_MAGNITUDE), or None."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if isinstance(value, float) and not math.isfinite(value):
        return f"must be a finite number, got {value}"
    if abs(value) > MAX_MAGNITUDE:
        return f"{float(value):.6g} is beyond +-{MAX_MAGNITUDE:g}; check the value and its unit"
    return None


def parse_number(text: str) -> float:
    """A float from text under the number rule; ValueError (with no quote of the text) otherwise."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise ValueError("not a number") from None
    problem = number_problem(value)
    if problem:
        raise ValueError(problem)
    return value


def whole_steps(span: float, step: float, limit: int) -> int | None:
    """round(span / step) when it is finite and at most `limit`, else None (never an OverflowError)."""
    ratio = span / step if step > 0 else math.inf
    if not math.isfinite(ratio) or ratio > limit + 1:
        return None
    return round(ratio)


#: Largest memory a run's record may need (docs/reliability.md). The record is preallocated, rows x
#: columns doubles, and the CSV writer stacks one more copy; a ground-motion signal is an array over
#: the whole grid, three of them, with its FFT work and the transmissibility analysis on top.
MAX_RUN_BYTES = 4 << 30
#: Doubles per step a ground-motion run allocates besides its record, measured: seismic.yaml's tdc
#: case at 100 s and 600 s simulated grows by 123 B per step with record.interval = 10 ms (25.6 B of
#: it the record) and by 343 B per step at 1 ms (256 B the record): 12 and 11 doubles, 13 to cover both. With 6, the
#: estimate let seismic at experiment.stop = 45000 s (10 ms record) pass as 3.3 GB; it peaked at 5 GB.
GROUND_MOTION_DOUBLES_PER_STEP = 13


def run_bytes(n_steps: int, stride: int, n_columns: int, ground_motion: bool) -> int:
    """Bytes a run of `n_steps` recording `n_columns` columns every `stride` steps will allocate."""
    rows = n_steps // stride + 1
    record = 2 * rows * (n_columns + 1) * 8
    signals = GROUND_MOTION_DOUBLES_PER_STEP * (n_steps + 1) * 8 if ground_motion else 0
    return record + signals


def run_memory_problem(n_steps: int, stride: int, n_columns: int, ground_motion: bool) -> str | None:
    """Why a run would not fit in MAX_RUN_BYTES (with what to change), or None."""
    need = run_bytes(n_steps, stride, n_columns, ground_motion)
    if need <= MAX_RUN_BYTES:
        return None
    return (f"the run would need about {need / 2**30:.1f} GiB for {n_steps // stride + 1} recorded rows of "
            f"{n_columns} columns, more than the {MAX_RUN_BYTES / 2**30:.0f} GiB a run may use; record less: a "
            "coarser record.interval or fewer record.variables (or a shorter experiment)")
