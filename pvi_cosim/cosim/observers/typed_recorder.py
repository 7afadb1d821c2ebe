"""The recorder of the typed loop: each recorded variable into a column of its own type.

Floats (Real, Float32, Float64) are stored as float64, integers (Integer, Enumeration, Int8..Int64,
UInt8..UInt32) as int64, UInt64 as uint64, Booleans as int8 0/1: a CSV column then keeps its type.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pvi_cosim.fmi.types import FmiType


class TypedRecorder:
    """Same contract as `Recorder` (rows, stride, record, observe, result_columns) for typed ports.

    `sources`: (column name, memoryview, index, type) per recorded variable; `signals`: (name,
    samples on the grid) for the external signals recorded as they are.
    """

    def __init__(self, sources: list[tuple[str, memoryview, int, FmiType]],
                 signals: list[tuple[str, np.ndarray]], n_steps: int, stride: int, start: float,
                 step: float) -> None:
        self.stride = stride
        self.start, self.step = start, step
        rows = n_steps // stride + 1
        self.columns: dict[str, np.ndarray] = {}
        self._copy: list[tuple[np.ndarray, memoryview, int]] = []
        for name, mv, idx, t in sources:
            col = np.zeros(rows, dtype=t.dtype)
            self.columns[name] = col
            self._copy.append((col, mv, idx))
        self.signals = signals
        self._rows = 0
        self._shared: Any = None
        #: (column array, memoryview, index) per recorded variable, for the typed C kernel
        self.copies = self._copy

    @property
    def rows(self) -> int:
        """Rows recorded so far (while the typed C kernel runs, its counter: the watchdog reads it)."""
        return self._shared.value if self._shared is not None else self._rows

    @rows.setter
    def rows(self, n: int) -> None:
        if self._shared is not None:
            self._shared.value = n
        else:
            self._rows = n

    def share_rows(self, counter: Any) -> None:
        """Count rows in `counter` (a ctypes c_int64, the C kernel's) from now on, or again here with None."""
        if counter is None and self._shared is not None:
            self._rows = self._shared.value
        elif counter is not None:
            counter.value = self.rows
        self._shared = counter

    def record(self, k_end: int) -> None:
        """Record the values at communication point k_end (= rows * stride)."""
        r = self.rows
        for col, mv, idx in self._copy:
            col[r] = mv[idx]
        self.rows = r + 1

    def observe(self, k: int, t: float) -> None:
        if (k + 1) % self.stride == 0:
            self.record(k + 1)

    def result_columns(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        n = self.rows
        times = self.start + np.arange(n) * self.stride * self.step
        out: dict[str, Any] = {name: col[:n] for name, col in self.columns.items()}
        for name, values in self.signals:
            out[name] = np.asarray(values)[: n * self.stride: self.stride].copy()
        return times, out
