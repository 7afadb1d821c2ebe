"""The recorder: selected outputs every `stride` steps into one preallocated record."""

from __future__ import annotations

import contextlib
import ctypes
import os

import numpy as np

from pvi_cosim.core.atomic import check_target
from pvi_cosim.cosim import case_files
from pvi_cosim.fmi.fmu import RealPort, doubles


def _record(rows: int, width: int, columns: dict[str, int], start: float, dt: float) -> np.ndarray:
    """The record, NaN until written: in memory, or memory-mapped to the case's rows file when the
    caller asked for one (`pvi_cosim.cosim.case_files`), so that every row is on disk as it comes."""
    path = case_files.rows_file()
    if path is None or rows * width == 0:
        return np.full((rows, width), np.nan)
    check_target(path)  # never through a link someone put there
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)  # a rows file left by a run that was killed
    data = np.lib.format.open_memmap(path, mode="w+", dtype=np.float64, shape=(rows, width))
    data[:] = np.nan
    case_files.describe_rows(path, columns, start, dt)
    return data


class Recorder:
    """Stores selected outputs every `stride` steps into preallocated arrays (memory ~ rows x columns).

    A row is taken by copying each source port's buffer as one block (one numpy slice assignment per
    port instead of one Python item copy per variable); the columns are picked out at the end. The
    signal columns are not copied per row at all: row j holds signal[j*stride], sliced at the end.
    """

    def __init__(self, sources: list[tuple[str, RealPort, int]], signals: list[tuple[str, np.ndarray]],
                 n_steps: int, stride: int, start: float, step: float) -> None:
        self.sources = sources
        self.signals = signals
        self.stride = stride
        self.start, self.step = start, step
        rows = n_steps // stride + 1
        offsets: dict[int, int] = {}
        self._blocks: list[tuple[memoryview, int, int]] = []
        #: (ctypes buffer, offset in the row, size) per recorded port, for the C kernel
        self.block_ports: list[tuple[ctypes.Array, int, int]] = []
        width = 0
        for _, port, _ in sources:
            if id(port) not in offsets:
                offsets[id(port)] = width
                self._blocks.append((doubles(port.values)[: port.size], width, width + port.size))
                self.block_ports.append((port.values, width, port.size))
                width += port.size
        self._cols = [offsets[id(port)] + idx for _, port, idx in sources]
        self.width = width
        self.data = _record(rows, width, {name: col for (name, _, _), col in zip(sources, self._cols, strict=True)},
                            start, step * stride)
        self._flat = memoryview(self.data.reshape(-1))
        self._rows = 0
        self._shared: ctypes.c_int64 | None = None

    @property
    def rows(self) -> int:
        """Rows recorded so far (while the C kernel runs, its counter: the watchdog reads it)."""
        return self._shared.value if self._shared is not None else self._rows

    @rows.setter
    def rows(self, n: int) -> None:
        if self._shared is not None:
            self._shared.value = n
        else:
            self._rows = n

    def share_rows(self, counter: ctypes.c_int64 | None) -> None:
        """Count rows in `counter` (the C kernel's) from now on, or again in Python with None."""
        if counter is None and self._shared is not None:
            self._rows = self._shared.value
        elif counter is not None:
            counter.value = self.rows
        self._shared = counter

    def record(self, k_end: int) -> None:
        """Record the state at communication point k_end (= rows * stride)."""
        o = self.rows * self.width
        flat = self._flat
        for view, a, b in self._blocks:
            flat[o + a: o + b] = view
        self.rows += 1

    def observe(self, k: int, t: float) -> None:
        if (k + 1) % self.stride == 0:
            self.record(k + 1)

    def close(self) -> None:
        """Unmap a memory-mapped record (its descriptor closes now, not whenever the GC gets to it)."""
        if isinstance(self.data, np.memmap):
            self._flat.release()
            mm = self.data._mmap
            self.data = np.zeros((0, self.width))
            self._flat = memoryview(self.data.reshape(-1))
            if mm is not None:
                with contextlib.suppress(BufferError):  # a view still alive: its GC closes it instead
                    mm.close()

    def result_columns(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Recorded columns as views on the record (no second copy of a long run's data; the record
        belongs to this result alone; a memory-mapped record is copied once); signal columns as copies,
        so that a change to a result never reaches the caller's signals, which the next case of a scenario reuses."""
        n = self.rows
        times = self.start + np.arange(n) * self.stride * self.step
        # a memory-mapped record (case_files) is copied out, so that the result does not hold its file
        data = np.array(self.data[:n]) if isinstance(self.data, np.memmap) else self.data
        columns = {name: data[:n, col] for (name, _, _), col in zip(self.sources, self._cols, strict=True)}
        for name, values in self.signals:
            if isinstance(values, np.ndarray):
                columns[name] = values[: n * self.stride: self.stride].copy()
            else:  # a stream (pvi_cosim.signals.streams): evaluated at the recorded rows only
                columns[name] = np.asarray(values.take(np.arange(n) * self.stride), dtype=float)
        return times, columns
