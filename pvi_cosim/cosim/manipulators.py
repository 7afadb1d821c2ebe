"""Manipulators: what the master writes into FMU inputs before each step besides the connections
(after OSP libcosim's manipulators): the external signals of the disturbances."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pvi_cosim.fmi.fmu import RealPort


@dataclass
class SignalFeed:
    """Writes `values[k]` into one slot of an FMU input port before each step k (`values`: an array,
    or for the C kernel a `pvi_cosim.signals.streams.Stream`)."""

    name: str
    values: np.ndarray | Any
    port: RealPort
    index: int


def is_stream(values: object) -> bool:
    """A signal evaluated on demand (`pvi_cosim.signals.streams.Stream`), not an array of samples."""
    return not isinstance(values, np.ndarray) and hasattr(values, "chunk") and hasattr(values, "take")
