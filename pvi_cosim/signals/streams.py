"""Signals evaluated on demand, so that a run's memory does not grow with its length.

`pvi_cosim.cosim.master.simulate` takes, for each external signal, either an array of its N+1 samples on
the grid t_k = start + k*step, or a `Stream`: an object that gives any range of those samples
(`chunk(k0, k1)`) or any chosen samples (`take(indices)`). The master's C kernel evaluates a stream
chunk by chunk and the recorder only at the recorded rows; everything that wants an array (the
Python loop, the libcosim engine) gets one from `np.asarray(stream)`, with the same values.

- `Constant`: one value everywhere (the ground at rest when a scenario has no ground motion);
- `Sparse`: zero except on a few windows of samples computed up front (hammer blows).

`hammer_force` builds the hammer force as a `Sparse` stream whose samples equal, bit for bit, those
of `signals.evaluate_force(hammers, t)` on the whole grid (see its docstring for why).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


class Stream:
    """A signal with `n` samples on the co-simulation grid, evaluated on demand."""

    #: the value of every sample when the stream is constant, else None
    constant: float | None = None

    def __init__(self, n: int) -> None:
        self.n = int(n)

    def __len__(self) -> int:
        return self.n

    def chunk(self, k0: int, k1: int) -> np.ndarray:
        """Samples k0 .. k1-1."""
        raise NotImplementedError

    def take(self, indices: np.ndarray) -> np.ndarray:
        """The samples at `indices` (each in 0 .. n-1)."""
        raise NotImplementedError

    def __array__(self, dtype: object = None, copy: object = None) -> np.ndarray:
        out = self.chunk(0, self.n)
        return out if dtype is None else out.astype(dtype, copy=False)


class Constant(Stream):
    """The same value at every sample."""

    def __init__(self, n: int, value: float = 0.0) -> None:
        super().__init__(n)
        self.constant = float(value)

    def chunk(self, k0: int, k1: int) -> np.ndarray:
        return np.full(max(0, min(k1, self.n) - k0), self.constant)

    def take(self, indices: np.ndarray) -> np.ndarray:
        return np.full(len(indices), self.constant)


class Sparse(Stream):
    """Zero except on windows: `windows` is a list of (first sample index, values), not overlapping."""

    def __init__(self, n: int, windows: Sequence[tuple[int, np.ndarray]]) -> None:
        super().__init__(n)
        self.windows = sorted(((int(a), np.asarray(v, dtype=float)) for a, v in windows), key=lambda w: w[0])
        for (a, v), (b, _) in zip(self.windows, self.windows[1:], strict=False):
            if a + len(v) > b:
                raise ValueError("overlapping windows")

    def chunk(self, k0: int, k1: int) -> np.ndarray:
        k1 = min(k1, self.n)
        out = np.zeros(max(0, k1 - k0))
        for a, v in self.windows:
            lo, hi = max(a, k0), min(a + len(v), k1)
            if lo < hi:
                out[lo - k0: hi - k0] = v[lo - a: hi - a]
        return out

    def take(self, indices: np.ndarray) -> np.ndarray:
        indices = np.asarray(indices, dtype=np.int64)
        out = np.zeros(len(indices))
        for a, v in self.windows:
            inside = (indices >= a) & (indices < a + len(v))
            out[inside] = v[indices[inside] - a]
        return out


# -- the hammer force without the whole grid -----------------------------------------------------


def grid_step(start: float, step: float, n: int) -> float:
    """`np.mean(np.diff(t))` for t = start + np.arange(n + 1) * step, bit for bit, without the arrays.

    `signals.Hammer.force(t)` divides by this mean (`signals._grid_step`), so a force evaluated on
    a window of the grid must use exactly it. numpy sums a contiguous float64 array pairwise: blocks
    of at most 128 elements summed with 8 interleaved accumulators, larger ones split at a multiple
    of 8 near the middle; this repeats that order on the differences generated one at a time.
    tests/test_streams.py checks it against numpy on many grids.
    """
    return _pairwise(start, step, 0, n) / n


def _diff(start: float, step: float, i: int) -> float:
    return (start + (i + 1) * step) - (start + i * step)


def _pairwise(start: float, step: float, i0: int, n: int) -> float:
    if n > 128:
        n2 = n // 2
        n2 -= n2 % 8
        return _pairwise(start, step, i0, n2) + _pairwise(start, step, i0 + n2, n - n2)
    if n < 8:
        res = 0.0
        for i in range(i0, i0 + n):
            res += _diff(start, step, i)
        return res
    d = [_diff(start, step, i) for i in range(i0, i0 + n)]
    r = d[:8]
    m = n - n % 8
    for i in range(8, m, 8):
        for j in range(8):
            r[j] += d[i + j]
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for i in range(m, n):
        res += d[i]
    return res


def grid_is_uniform(start: float, step: float, n: int) -> bool:
    """True when every difference of the grid is certainly within `signals._grid_step`'s tolerance
    (each t_k is rounded once after an exact-enough product, so a difference is off by at most a few
    ulps of the largest |t|); False means "check on the real grid"."""
    big = max(abs(start), abs(start + n * step))
    slack = 4 * float(np.spacing(big)) + 4 * float(np.spacing(n * step))
    return step > 0 and slack <= 1e-6 * step


def hammer_force(hammers: Sequence[object], start: float, step: float, n: int) -> Sparse | None:
    """The summed force of `hammers` on the grid of `n` samples as a `Sparse` stream, or None when
    this grid needs the whole-grid evaluation (a grid whose rounding `grid_is_uniform` cannot vouch for).

    Bit-identical to `signals.evaluate_force(hammers, start + np.arange(n) * step)`: a pulse's
    force is zero outside a few steps around it, every sample depends only on its own t_k, the
    grid step `grid_step` (the same double) and the pulse, and within a window the same elements
    go through the same numpy operations in the same order as on the whole grid.
    """
    if n < 2 or not grid_is_uniform(start, step, n - 1):
        return None
    if not all(math.isfinite(h.width) and math.isfinite(h.amplitude) for h in hammers):  # type: ignore[attr-defined]
        return None
    dt = grid_step(start, step, n - 1)
    spans = []
    for h in hammers:
        for ti in h.times:  # type: ignore[attr-defined]
            if not math.isfinite(ti):  # never inside the grid: no force on it, as on the whole grid
                continue
            lo = math.floor((ti - start) / step) - 3
            hi = math.ceil((ti + h.width - start) / step) + 3  # type: ignore[attr-defined]
            lo, hi = max(0, lo), min(n, hi)
            if lo < hi:
                spans.append([lo, hi])
    spans.sort()
    merged: list[list[int]] = []
    for lo, hi in spans:
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    windows = []
    for lo, hi in merged:
        t = start + np.arange(lo, hi) * step
        total = np.zeros(t.size)
        for h in hammers:
            force = h.force_at(t) if h.hold == "sample" else h.step_average(t, dt)  # type: ignore[attr-defined]
            total = total + force
        windows.append((lo, total))
    return Sparse(n, windows)
