"""The registry of disturbance kinds: what a scenario's `kind:` may name, and what each drives.

A kind is a source class (a dataclass whose fields are the scenario keys; pydantic checks them),
what it drives (the force on the payload, or the base motion), which keys name files (resolved
against the scenario's folder and checked to exist) and an optional up-front check of the built
source. A new kind is one module with its source class plus one `register(...)` line
(docs/architecture.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from pvi_cosim.core.errors import BadInput
from pvi_cosim.signals import record, sources, table_kind

FORCE = "force"  # the kind's sources add up to the `force` signal
BASE_MOTION = "base_motion"  # ... to the base displacement, velocity and acceleration
TABLE = "table"  # the kind offers one signal per column, `<name>.<column>` (signals.table_kind)


@dataclass(frozen=True)
class Kind:
    name: str
    source: type
    drives: str  # FORCE, BASE_MOTION or TABLE
    #: keys holding file paths: resolved against the scenario's folder, must exist
    path_keys: tuple[str, ...] = ()
    #: called with the built source and its key ("file: disturbances.NAME.KEY"); raises BadInput
    check: Callable[[Any, str], None] | None = None
    #: when a force source's first event starts [s] (the settling time is measured from it)
    onset: Callable[[Any], float | None] | None = None


_KINDS: dict[str, Kind] = {}


def register(kind: Kind) -> None:
    _KINDS[kind.name] = kind


def names() -> list[str]:
    return list(_KINDS)


def get(name: str) -> Kind | None:
    return _KINDS.get(name)


def of(source: object) -> Kind:
    """The kind of a built source."""
    for kind in _KINDS.values():
        if type(source) is kind.source:
            return kind
    raise TypeError(f"{type(source).__name__} is not a registered disturbance source")


def drives_force(source: object) -> bool:
    return of(source).drives == FORCE


def _check_csv_record(record: sources.CsvRecord, key: str) -> None:
    """Read a CSV record once up front so every way it can be malformed is named by its key."""
    try:
        _, acc = record.read()
    except StopIteration:
        raise BadInput(f"{key}: {record.path} is empty; it needs a header row and at least 4 samples") from None
    except UnicodeDecodeError as exc:
        raise BadInput(f"{key}: {record.path} is not UTF-8 text (byte {exc.start})") from None
    except IndexError:
        raise BadInput(f"{key}: {record.path}: a row has fewer columns than time_column/accel_column need") from None
    except (OSError, ValueError) as exc:
        raise BadInput(f"{key}: {' '.join(str(exc).split())}") from None
    if not np.all(np.isfinite(acc)):
        raise BadInput(f"{key}: {record.path}: the acceleration column holds non-finite values")


def _hammer_onset(hammer: sources.Hammer) -> float | None:
    return min(hammer.times) if hammer.times else None


register(Kind("hammer", sources.Hammer, FORCE, onset=_hammer_onset))
register(Kind("band_limited", sources.BandLimitedRandom, BASE_MOTION))
register(Kind("jumping", sources.Jumping, BASE_MOTION))
register(Kind("csv", sources.CsvRecord, BASE_MOTION, path_keys=("path",), check=_check_csv_record))
register(Kind("record", record.Record, BASE_MOTION, path_keys=("path",), check=_check_csv_record))
register(Kind("table", table_kind.TableSource, TABLE, path_keys=("path",), check=table_kind.check_table))
