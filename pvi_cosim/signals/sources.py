"""Disturbance sources for the co-simulation: hammer impacts on the payload and ground motion.

Every source is evaluated on a uniform time grid ``t = start + k*dt`` (``dt`` is the co-simulation
communication step) and returns arrays on that grid. Sign convention: positive upward, as in the
interface contract (``docs/interfaces.md``). All randomness comes from
``numpy.random.default_rng(seed)``, so a source with a given seed evaluated on a given grid always
returns the same arrays; a different grid (length or step) gives a different realisation.

Two kinds of source exist:

* force sources (:class:`Hammer`) have ``force(t) -> F`` [N], the direct disturbance ``F_d``;
* base-motion sources (:class:`BandLimitedRandom`, :class:`Jumping`, :class:`CsvRecord`) have
  ``base_motion(t) -> BaseMotion`` with ground displacement [m], velocity [m/s] and acceleration
  [m/s2] that are mutually consistent (``v`` is the time integral of ``a`` and ``x`` that of ``v``).

:class:`Sum` combines either kind; :func:`evaluate_force` and :func:`evaluate_base_motion` are the
entry points the master uses. The model of each source is described in ``docs/signals.md``.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np
from scipy import fft as sp_fft
from scipy import interpolate
from scipy import signal as sp_signal

from pvi_cosim.core.limits import MAX_CSV_BYTES, MAX_CSV_FIELD, parse_number

__all__ = [
    "VC_CURVES",
    "BandLimitedRandom",
    "BaseMotion",
    "BaseMotionSource",
    "CsvRecord",
    "ForceSource",
    "Hammer",
    "Jumping",
    "Sum",
    "evaluate_base_motion",
    "evaluate_force",
    "fade_in",
    "integrate_acceleration",
    "vc_curve",
]

#: BBN / Gordon vibration criteria [m/s]: the rms velocity allowed in every 1/3-octave band of
#: the constant-velocity part of each curve (see :func:`vc_curve` for the low-frequency shape).
VC_CURVES: dict[str, float] = {
    "VC-A": 50e-6,
    "VC-B": 25e-6,
    "VC-C": 12.5e-6,
    "VC-D": 6.25e-6,
    "VC-E": 3.12e-6,
}

# The original criteria (Gordon 1991) end at 80 Hz; VC-A and VC-B start at 4 Hz with a
# constant-acceleration segment up to 8 Hz, VC-C..VC-E are flat in velocity from 1 Hz.
_VC_F_MAX = 80.0
_VC_CORNER = 8.0


def vc_curve(name: str, freqs: np.ndarray | Sequence[float], *, legacy_shape: bool = True) -> np.ndarray:
    """One-third-octave rms velocity limit [m/s] of a BBN vibration criterion at ``freqs`` [Hz].

    Parameters
    ----------
    name : str
        ``"VC-A"`` ... ``"VC-E"`` (keys of :data:`VC_CURVES`; case-insensitive, ``"VCC"`` works).
    freqs : array_like
        Frequencies [Hz], normally 1/3-octave band centres.
    legacy_shape : bool, optional
        True (default) gives the shape of the original criteria (Gordon 1991, used by the paper's
        Fig. 7): VC-A and VC-B are defined from 4 Hz and hold constant *acceleration*
        ``2*pi*8*V`` (about 260 and 130 micro-g) from 4 to 8 Hz, i.e. velocity ``V*8/f``, and
        constant velocity ``V`` from 8 to 80 Hz; VC-C, VC-D and VC-E are constant velocity from
        1 to 80 Hz. False gives the later (IEST-RP-CC012.2, Amick 2005) shape: every curve flat
        from 1 to 80 Hz.

    Returns
    -------
    ndarray
        Velocity limit [m/s], ``nan`` outside the frequency range where the curve is defined, so a
        plot leaves it blank.
    """
    key = name.upper().replace("_", "-")
    if not key.startswith("VC-") and key.startswith("VC"):
        key = "VC-" + key[2:]
    if key not in VC_CURVES:
        raise ValueError(f"unknown vibration criterion {name!r}; known: {', '.join(VC_CURVES)}")
    level = VC_CURVES[key]
    f = np.asarray(freqs, dtype=float)
    out = np.full(f.shape, level)
    if legacy_shape and key in ("VC-A", "VC-B"):
        f_min = 4.0
        low = f < _VC_CORNER
        out[low] = level * _VC_CORNER / f[low]
    else:
        f_min = 1.0
    # A small tolerance keeps the nominal band centres (e.g. 10**0.6 = 3.98 Hz) on the curve.
    out[(f < f_min * 10 ** (-1 / 20)) | (f > _VC_F_MAX * 10 ** (1 / 20))] = np.nan
    return out


# --------------------------------------------------------------------------------------------
# Grid and spectral helpers


def _grid_step(t: np.ndarray) -> float:
    """Step [s] of a uniform grid; ValueError when the grid is not uniform or too short."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError("a time grid needs at least two samples")
    steps = np.diff(t)
    dt = float(steps.mean())
    if dt <= 0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise ValueError("the time grid must be uniform and increasing")
    return dt


def _spectral_integrals(a_spec: np.ndarray, n_fft: int, dt: float, n: int, f_min: float
                        ) -> BaseMotion:
    """x, v, a from the one-sided spectrum of the acceleration on an ``n_fft`` FFT grid.

    Integration divides by ``j*omega``; bins below ``f_min`` (always DC) are zeroed in all three
    signals alike, so the returned a is exactly the derivative of v and v that of x. x is
    shifted to zero mean over the ``n`` returned samples.
    """
    f = sp_fft.rfftfreq(n_fft, dt)
    a_spec = np.where(f >= max(f_min, 0.0), a_spec, 0.0)
    a_spec[0] = 0.0
    jw = 2j * np.pi * f
    jw[0] = 1.0  # DC is zero anyway; avoids dividing by zero
    v_spec = a_spec / jw
    x_spec = v_spec / jw
    a = sp_fft.irfft(a_spec, n_fft)[:n]
    v = sp_fft.irfft(v_spec, n_fft)[:n]
    x = sp_fft.irfft(x_spec, n_fft)[:n]
    # With padding the zero DC holds over the FFT period, not over the record; a displacement is
    # only defined up to a constant, so pick the one that gives zero mean over the grid.
    return BaseMotion(x=x - x.mean(), v=v, a=a)


def integrate_acceleration(a: np.ndarray, dt: float, f_min: float = 0.1, pad: float | None = None
                           ) -> BaseMotion:
    """Consistent displacement and velocity of a sampled acceleration record, high-passed at f_min.

    Parameters
    ----------
    a : ndarray
        Acceleration [m/s2] on a uniform grid of step ``dt`` [s].
    f_min : float, optional
        Frequency [Hz] below which the content (and the DC) is removed before integrating, so that
        neither v nor x drifts. Default 0.1 Hz, the lower limit of the paper's accelerometer.
    pad : float, optional
        Zero padding [s] appended before the FFT, so that the slow tails of the integrals do not
        wrap around onto the start of the record. Default ``max(2/f_min, 10 s)``.

    Returns
    -------
    BaseMotion
        x [m], v [m/s] and the high-passed a [m/s2]; the three are samples of one band-limited
        continuous signal and its integrals.
    """
    a = np.asarray(a, dtype=float)
    n = a.size
    if pad is None:
        pad = max(2.0 / f_min, 10.0) if f_min > 0 else 10.0
    n_fft = sp_fft.next_fast_len(n + int(math.ceil(pad / dt)), real=True)
    return _spectral_integrals(sp_fft.rfft(a, n_fft), n_fft, dt, n, f_min)


# --------------------------------------------------------------------------------------------
# Result type and source protocols


@dataclass(frozen=True, eq=False)
class BaseMotion:
    """Ground motion on a time grid: displacement x [m], velocity v [m/s], acceleration a [m/s2].

    Positive upward. Instances add with ``+`` (sample by sample), which is how :class:`Sum` works.
    """

    x: np.ndarray
    v: np.ndarray
    a: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> BaseMotion:
        """Ground at rest on ``n`` samples."""
        return cls(np.zeros(n), np.zeros(n), np.zeros(n))

    def __add__(self, other: BaseMotion) -> BaseMotion:
        return BaseMotion(self.x + other.x, self.v + other.v, self.a + other.a)


@runtime_checkable
class ForceSource(Protocol):
    """Anything with ``force(t) -> F`` [N] on a uniform grid."""

    def force(self, t: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class BaseMotionSource(Protocol):
    """Anything with ``base_motion(t) -> BaseMotion`` on a uniform grid."""

    def base_motion(self, t: np.ndarray) -> BaseMotion: ...


# --------------------------------------------------------------------------------------------
# Direct disturbance


@dataclass
class Hammer:
    """Half-sine hammer impacts on the payload (the paper's rubber-hammer direct disturbance).

    Pulse ``i`` is ``F(t) = amplitude * sin(pi*(t - t_i)/width)`` for ``t_i <= t < t_i + width``,
    zero elsewhere; overlapping pulses add. Each pulse delivers the impulse
    ``amplitude * 2*width/pi`` [N s].

    Parameters
    ----------
    amplitude : float
        Peak force [N]; positive pushes the payload upward, so a hammer blow from above is
        negative.
    width : float
        Pulse duration [s].
    times : list of float
        Start times ``t_i`` [s] of the pulses.
    hold : {"average", "sample"}
        What :meth:`force` returns. ``"average"`` (default): the mean force over each step
        ``[t_k, t_k + dt]`` (exact integral of the half-sine), which is what a zero-order-hold
        master must apply so that the impulse it delivers is exactly ``amplitude*2*width/pi``
        even when the pulse lasts only a few steps or starts between grid points. ``"sample"``:
        the point values ``F(t_k)`` (:meth:`force_at`), whose ZOH impulse is only approximate.
    """

    amplitude: float
    width: float
    times: list[float] = field(default_factory=list)
    hold: Literal["average", "sample"] = "average"

    def __post_init__(self) -> None:
        if not self.width > 0:
            raise ValueError("hammer width must be positive")
        if self.hold not in ("average", "sample"):
            raise ValueError("hold must be 'average' or 'sample'")

    @property
    def impulse(self) -> float:
        """Impulse of one pulse [N s]: ``amplitude * 2*width/pi``."""
        return self.amplitude * 2.0 * self.width / math.pi

    def force_at(self, t: np.ndarray) -> np.ndarray:
        """Instantaneous force F(t) [N] at the instants ``t`` [s] (any grid)."""
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        for ti in self.times:
            s = t - ti
            inside = (s >= 0) & (s < self.width)
            out[inside] += self.amplitude * np.sin(np.pi * s[inside] / self.width)
        return out

    def step_average(self, t: np.ndarray, dt: float) -> np.ndarray:
        """Mean force [N] over each interval ``[t_k, t_k + dt]``, from the analytic integral.

        ``sum(step_average(t, dt)) * dt`` equals ``len(times) * impulse`` exactly for pulses that
        lie inside ``[t[0], t[-1] + dt]``.
        """
        t = np.asarray(t, dtype=float)
        out = np.zeros_like(t)
        k = math.pi / self.width
        for ti in self.times:
            lo = np.maximum(t, ti)
            hi = np.minimum(t + dt, ti + self.width)
            hit = hi > lo
            # integral of A sin(k (s - ti)) ds over [lo, hi] = A/k [cos(k(lo-ti)) - cos(k(hi-ti))]
            out[hit] += (self.amplitude / k) * (np.cos(k * (lo[hit] - ti)) - np.cos(k * (hi[hit] - ti)))
        return out / dt

    def force(self, t: np.ndarray, dt: float | None = None) -> np.ndarray:
        """Force [N] to hold over each step of the grid ``t`` [s]; see ``hold``.

        ``dt`` [s] defaults to the grid step; give it when ``t`` has a single sample.
        """
        if self.hold == "sample":
            return self.force_at(t)
        return self.step_average(t, _grid_step(t) if dt is None else dt)


# --------------------------------------------------------------------------------------------
# Ground motion


@dataclass
class BandLimitedRandom:
    """Stationary Gaussian ground motion with a flat spectrum between f_low and f_high.

    The one-sided spectrum of the quantity named by ``flat`` (acceleration or velocity) has
    independent complex-Gaussian coefficients of equal variance on the FFT bins in
    ``[f_low, f_high]`` and zero elsewhere; x, v, a follow by exact division by ``j*omega``. The
    FFT length equals the grid length, so the record is one period of the synthetic signal and
    x and v have zero mean over it. The result is then scaled so that the rms over the grid of
    the quantity named by ``level_kind`` equals ``level`` exactly.

    Parameters
    ----------
    f_low, f_high : float
        Band edges [Hz], ``0 < f_low < f_high < fs/2``.
    level : float
        Target rms: [m/s] for ``level_kind="velocity_rms"``, [m/s2] for ``"accel_rms"``.
    seed : int
        Seed of ``numpy.random.default_rng``.
    level_kind : {"velocity_rms", "accel_rms"}
    flat : {"accel", "velocity"}
        Which spectrum is flat in the band (default acceleration, i.e. velocity PSD ~ 1/f^2).
    """

    f_low: float
    f_high: float
    level: float
    seed: int = 0
    level_kind: Literal["velocity_rms", "accel_rms"] = "velocity_rms"
    flat: Literal["accel", "velocity"] = "accel"

    def __post_init__(self) -> None:
        if not 0 < self.f_low < self.f_high:
            raise ValueError("need 0 < f_low < f_high")
        if self.level_kind not in ("velocity_rms", "accel_rms"):
            raise ValueError("level_kind must be 'velocity_rms' or 'accel_rms'")
        if self.flat not in ("accel", "velocity"):
            raise ValueError("flat must be 'accel' or 'velocity'")

    def base_motion(self, t: np.ndarray) -> BaseMotion:
        """Ground motion on the uniform grid ``t`` [s]."""
        dt = _grid_step(t)
        n = len(t)
        if self.f_high >= 0.5 / dt:
            raise ValueError(f"f_high={self.f_high} Hz is not below the Nyquist frequency {0.5 / dt} Hz")
        rng = np.random.default_rng(self.seed)
        f = sp_fft.rfftfreq(n, dt)
        band = (f >= self.f_low) & (f <= self.f_high)
        if not band.any():
            raise ValueError("the record is too short to resolve the band [f_low, f_high]")
        coef = np.zeros(f.size, dtype=complex)
        coef[band] = rng.standard_normal(band.sum()) + 1j * rng.standard_normal(band.sum())
        if self.flat == "velocity":
            coef *= 2j * np.pi * f  # flat velocity -> acceleration grows with omega
        motion = _spectral_integrals(coef, n, dt, n, self.f_low * 0.5)
        quantity = motion.v if self.level_kind == "velocity_rms" else motion.a
        scale = self.level / np.sqrt(np.mean(quantity**2))
        return BaseMotion(motion.x * scale, motion.v * scale, motion.a * scale)


@dataclass
class Jumping:
    """Ground motion of a person jumping near the isolator (the disturbance of the paper's Fig. 7).

    Model: impacts at ``t_i = first + i*interval + e_i`` with ``e_i ~ N(0, jitter^2)`` and
    amplitudes ``s_i ~ lognormal(0, amplitude_spread)``; each impact gives the ground velocity
    response ``g(t - t_i)`` of

    ``G(s) = [M(s) + broadband_weight * B(s)] * L(s)``, where

    * ``M(s) = 2*zeta*w_g*s / (s^2 + 2*zeta*w_g*s + w_g^2)`` is the mobility of the floor mode
      (``w_g = 2*pi*ground_freq``, ``zeta = ground_damping``), normalised to gain 1 at resonance,
      a decaying oscillation at ground_freq;
    * ``B(s) = w_c/(s + w_c) * s/(s + w_h)`` is the broadband, quasi-static low-frequency part of
      the floor deflection under the landing (``w_c = 2*pi*broadband_corner``,
      ``w_h = 2*pi*high_pass``);
    * ``L(s)`` is a 4th-order Butterworth low-pass at ``cutoff`` [Hz] (soil and floor attenuation).

    ``g`` is scaled so that one nominal impact alone has peak ground velocity ``peak_velocity``.
    The defaults give 1/3-octave band velocities between about 0.5 and 1 times VC-C
    (12.5 um/s rms) over the 4-31.5 Hz bands, with the maximum near VC-C and a line at the jumping
    frequency 1/interval, as in the paper's Fig. 7.

    The response is synthesised in the frequency domain over the grid plus ``pad`` [s] of zero
    padding (so that the last impacts' tails do not wrap onto the start); x and a follow from v by
    exact division/multiplication by ``j*omega`` with the DC removed. The ground is at rest before
    the first impact.
    """

    interval: float = 0.5
    ground_freq: float = 16.0
    ground_damping: float = 0.25
    peak_velocity: float = 1.9e-4
    seed: int = 0
    jitter: float = 0.06
    amplitude_spread: float = 0.2
    first: float = 0.25
    broadband_corner: float = 6.0
    broadband_weight: float = 2.5
    high_pass: float = 0.7
    cutoff: float = 35.0
    pad: float = 4.0

    def __post_init__(self) -> None:
        if not self.interval > 0:
            raise ValueError("interval must be positive")
        if not (self.ground_freq > 0 and self.ground_damping > 0):
            raise ValueError("ground_freq and ground_damping must be positive")

    def _transfer(self, f: np.ndarray) -> np.ndarray:
        s = 2j * np.pi * f
        wg = 2 * np.pi * self.ground_freq
        zeta = self.ground_damping
        mode = 2 * zeta * wg * s / (s**2 + 2 * zeta * wg * s + wg**2)
        wc = 2 * np.pi * self.broadband_corner
        wh = 2 * np.pi * self.high_pass
        broad = (wc / (s + wc)) * (s / (s + wh))
        b, a = sp_signal.butter(4, 2 * np.pi * self.cutoff, analog=True)
        _, low = sp_signal.freqs(b, a, worN=2 * np.pi * f)
        return (mode + self.broadband_weight * broad) * low

    def impact_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Impact times [s] inside the grid and their relative amplitudes [1]."""
        rng = np.random.default_rng(self.seed)
        t0, t1 = float(t[0]), float(t[-1])
        n_imp = max(int(math.floor((t1 - t0 - self.first) / self.interval)) + 1, 0)
        nominal = t0 + self.first + self.interval * np.arange(n_imp)
        times = nominal + rng.normal(0.0, self.jitter, n_imp)
        amps = rng.lognormal(0.0, self.amplitude_spread, n_imp)
        keep = (times >= t0) & (times <= t1)
        return times[keep], amps[keep]

    def base_motion(self, t: np.ndarray) -> BaseMotion:
        """Ground motion on the uniform grid ``t`` [s]."""
        dt = _grid_step(t)
        n = len(t)
        n_fft = sp_fft.next_fast_len(n + int(math.ceil(self.pad / dt)), real=True)
        f = sp_fft.rfftfreq(n_fft, dt)
        g_spec = self._transfer(f)
        # Impacts fall on the nearest grid sample; at dt = 1 ms that is far finer than the jitter.
        times, amps = self.impact_times(t)
        train = np.zeros(n_fft)
        np.add.at(train, np.rint((times - t[0]) / dt).astype(int), amps)
        peak = np.max(np.abs(sp_fft.irfft(g_spec, n_fft)))
        v_spec = sp_fft.rfft(train) * g_spec * (self.peak_velocity / peak)
        return _spectral_integrals(v_spec * 2j * np.pi * f, n_fft, dt, n, 0.0)


@dataclass
class CsvRecord:
    """Ground acceleration read from a CSV file (header row), resampled and integrated.

    The record ``a(t) = scale * column[accel_column]`` at ``column[time_column]`` [s] (any,
    possibly non-uniform, increasing times) is low-pass filtered at 0.45 of the grid rate when it
    is sampled faster than the grid (anti-aliasing, zero-phase ``sosfiltfilt``), interpolated
    onto the grid with a cubic spline (grid time ``t`` reads record time ``t + offset``; zero
    outside the record), then high-passed at ``f_min`` and integrated by
    :func:`integrate_acceleration`.
    The returned a is the high-passed acceleration, consistent with v and x.

    Parameters
    ----------
    path : str or Path
    time_column, accel_column : str or int
        Column names from the header row, or 0-based column indices.
    scale : float
        Factor to m/s2 (e.g. 9.80665 for a record in g).
    f_min : float
        High-pass frequency [Hz] of the integration (default 0.1 Hz).
    offset : float
        Record time [s] that corresponds to grid time 0.
    """

    path: str | Path
    time_column: str | int = 0
    accel_column: str | int = 1
    scale: float = 1.0
    f_min: float = 0.1
    offset: float = 0.0

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """Time [s] and scaled acceleration [m/s2] columns of the file."""
        size = os.stat(self.path).st_size
        if size > MAX_CSV_BYTES:
            raise ValueError(f"{self.path}: {size} bytes, more than a CSV record may be ({MAX_CSV_BYTES})")
        with open(self.path, newline="") as fh:
            reader = csv.reader(fh)
            try:
                header = [h.strip() for h in next(reader)]
                rows = [r for r in reader if r and any(c.strip() for c in r)]
            except csv.Error:
                # Never quote the file: its content is not ours to echo (it may not even be a record).
                raise ValueError(f"{self.path}: line {reader.line_num}: not a CSV row (a field longer than "
                                 f"{MAX_CSV_FIELD} characters, or a stray quote)") from None

        def index(col: str | int) -> int:
            if isinstance(col, int):
                return col
            if col not in header:
                raise ValueError(f"{self.path}: no column {col!r:.40} among the header's {len(header)} columns")
            return header.index(col)

        it, ia = index(self.time_column), index(self.accel_column)
        data = np.empty((len(rows), 2))
        for i, r in enumerate(rows):
            for j, col in enumerate((it, ia)):
                try:
                    data[i, j] = parse_number(r[col])
                except ValueError as exc:
                    raise ValueError(f"{self.path}: data row {i + 1}, column {col}: {exc}") from None
        if data.shape[0] < 4:
            raise ValueError(f"{self.path}: need at least 4 samples")
        time, acc = data[:, 0], data[:, 1] * self.scale
        if np.any(np.diff(time) <= 0):
            raise ValueError(f"{self.path}: time column must be strictly increasing")
        return time, acc

    def base_motion(self, t: np.ndarray) -> BaseMotion:
        """Ground motion on the uniform grid ``t`` [s]."""
        dt = _grid_step(t)
        time, acc = self.read()
        rec_dt = float(np.median(np.diff(time)))
        if rec_dt < dt:
            # Filter on the record's own (near-uniform) rate before interpolating down.
            sos = sp_signal.butter(8, 0.45 / dt, fs=1.0 / rec_dt, output="sos")
            acc = sp_signal.sosfiltfilt(sos, acc)
        spline = interpolate.make_interp_spline(time, acc, k=3)
        tr = np.asarray(t, dtype=float) + self.offset
        inside = (tr >= time[0]) & (tr <= time[-1])
        a = np.zeros(tr.size)
        a[inside] = spline(tr[inside])
        return integrate_acceleration(a, dt, self.f_min)


@dataclass
class Sum:
    """Sum of sources: base motions add sample by sample, forces add too.

    A part that is not a base-motion source contributes nothing to :meth:`base_motion`, and one
    that is not a force source nothing to :meth:`force`, so one mixed list can describe a whole
    scenario.
    """

    parts: list[object] = field(default_factory=list)

    def base_motion(self, t: np.ndarray) -> BaseMotion:
        """Summed ground motion on the grid ``t`` [s]."""
        return evaluate_base_motion(self.parts, t)

    def force(self, t: np.ndarray) -> np.ndarray:
        """Summed force [N] on the grid ``t`` [s]."""
        return evaluate_force(self.parts, t)


def _as_list(sources: object) -> list[object]:
    if sources is None:
        return []
    if isinstance(sources, Iterable) and not isinstance(sources, (str, bytes)):
        return list(sources)
    return [sources]


def fade_in(motion: BaseMotion, t: np.ndarray, duration: float) -> BaseMotion:
    """Ground motion multiplied by a smooth ramp from 0 to 1 over ``[t[0], t[0] + duration]``.

    The ramp is the quintic smoothstep ``w(s) = 10 s^3 - 15 s^4 + 6 s^5`` (``s`` = elapsed
    fraction), which has zero first and second derivatives at both ends. The displacement is
    ``w*x`` and the velocity and acceleration are its exact derivatives
    (``w v + w' x`` and ``w a + 2 w' v + w'' x``), so consistency is kept while x, v and a all
    start at 0 -- the plant can start at rest with the ground at its reference position.
    """
    if duration <= 0:
        return motion
    t = np.asarray(t, dtype=float)
    s = np.clip((t - t[0]) / duration, 0.0, 1.0)
    ramp = (s > 0) & (s < 1)
    w = s**3 * (10 - 15 * s + 6 * s**2)
    w1 = np.where(ramp, 30 * s**2 * (1 - s) ** 2, 0.0) / duration
    w2 = np.where(ramp, 60 * s * (1 - s) * (1 - 2 * s), 0.0) / duration**2
    x, v, a = motion.x, motion.v, motion.a
    return BaseMotion(w * x, w * v + w1 * x, w * a + 2 * w1 * v + w2 * x)


def evaluate_base_motion(sources: object, t: np.ndarray, fade: float = 0.0) -> BaseMotion:
    """Sum of the ground motions of ``sources`` (one source, an iterable, or None) on grid ``t``.

    Sources without ``base_motion`` (e.g. hammers) are skipped; no base-motion source at all gives
    the ground at rest. ``fade`` > 0 [s] applies :func:`fade_in` over the first ``fade`` seconds,
    so that the motion starts from x = v = a = 0.
    """
    t = np.asarray(t, dtype=float)
    total = BaseMotion.zeros(t.size)
    for src in _as_list(sources):
        if isinstance(src, BaseMotionSource):
            total = total + src.base_motion(t)
    return fade_in(total, t, fade)


def evaluate_force(sources: object, t: np.ndarray) -> np.ndarray:
    """Sum of the forces [N] of ``sources`` (one source, an iterable, or None) on grid ``t``.

    Sources without ``force`` (ground motions) are skipped; hammers return their step-average
    force by default (see :class:`Hammer`).
    """
    t = np.asarray(t, dtype=float)
    total = np.zeros(t.size)
    for src in _as_list(sources):
        if isinstance(src, ForceSource):
            total = total + src.force(t)
    return total
