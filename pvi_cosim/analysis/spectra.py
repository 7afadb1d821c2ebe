"""Figures of merit of a run, as defined in sections 4.2 and 4.3 of the paper.

* :func:`transmissibility` -- eq. (27), ``T = G_SP / G_SS`` from base and payload accelerations;
  :func:`transmissibility_metrics` -- its peak and band RMS values (Table 3);
* :func:`settling_time` -- the 2 % settling time after a hammer impact (footnote 4);
* :func:`offline_H` and :func:`tde_error_ratio` -- the real uncertainty H of eq. (30) and the
  TDE error ``rms(H - Hhat)/rms(H)`` of section 4.3;
* :func:`third_octave_levels` -- 1/3-octave band rms spectra, compared with the VC curves
  (:func:`pvi_cosim.signals.sources.vc_curve`) in Fig. 7;
* :func:`psd`, :func:`rms` -- small helpers.

Spectra use ``scipy.signal.welch``/``csd``; the jerk uses ``scipy.signal.savgol_filter``.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from scipy import signal as sp_signal

__all__ = [
    "align_tde",
    "offline_H",
    "psd",
    "rms",
    "settling_time",
    "tde_error_ratio",
    "third_octave_centers",
    "third_octave_levels",
    "transmissibility",
    "transmissibility_metrics",
]


def rms(x: np.ndarray) -> float:
    """Root mean square ``sqrt(mean(x**2))`` of all samples of ``x`` (same unit as x)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        raise ValueError("rms of an empty array")
    return float(np.sqrt(np.mean(x**2)))


def _nperseg(fs: float, resolution: float) -> int:
    if not (fs > 0 and resolution > 0):
        raise ValueError("fs and resolution must be positive")
    return int(round(fs / resolution))


def psd(x: np.ndarray, fs: float, resolution: float, window: str = "hann",
        noverlap: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-sided power spectral density by Welch's method (``scipy.signal.welch``).

    Parameters
    ----------
    x : ndarray
        Signal, unit U, sampled at ``fs`` [Hz].
    resolution : float
        Frequency resolution [Hz]; ``nperseg = round(fs/resolution)``.
    window : str
        Window name for ``scipy.signal.get_window`` (default Hann).
    noverlap : int, optional
        Samples of overlap; default ``nperseg // 2`` (welch's default).

    Returns
    -------
    f : ndarray
        Frequencies [Hz].
    Pxx : ndarray
        PSD [U**2/Hz] (``scaling="density"``, mean removed per segment).
    """
    x = np.asarray(x, dtype=float)
    nperseg = _nperseg(fs, resolution)
    if x.size < nperseg:
        raise ValueError(f"record of {x.size} samples is shorter than one segment ({nperseg}) "
                         f"needed for {resolution} Hz resolution")
    return sp_signal.welch(x, fs=fs, window=window, nperseg=nperseg, noverlap=noverlap)


def transmissibility(base_acc: np.ndarray, payload_acc: np.ndarray, fs: float,
                     resolution: float = 0.2, averages: int | None = 50, window: str = "hann"
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Transmissibility from base to payload, eq. (27): ``T(f) = G_SP(f) / G_SS(f)``.

    ``G_SS`` is the auto-spectral density of the base (seismic) acceleration and ``G_SP`` the
    cross-spectral density from base to payload, ``scipy.signal.csd(base, payload)`` (i.e. the
    average of ``conj(S) * P``), so T is the H1 estimate of the frequency response
    payload/base. As in the paper: Hann window, ``nperseg = round(fs/resolution)`` (0.2 Hz ->
    5 s segments), an ensemble average of ``averages`` (50) segments without overlap
    (``noverlap=0``), mean removed per segment.

    The *last* ``averages * nperseg`` samples are used, so the start-up transient of a run is
    discarded. ``averages=None`` uses as many whole segments as fit, again aligned to the end.

    Parameters
    ----------
    base_acc, payload_acc : ndarray
        Base and payload accelerations (same unit, same length), sampled at ``fs`` [Hz].

    Returns
    -------
    f : ndarray
        Frequencies [Hz], spacing ``fs/nperseg``.
    T : ndarray of complex
        Transmissibility [1].

    Raises
    ------
    ValueError
        If the record is shorter than ``averages * nperseg`` (or than one segment when
        ``averages`` is None), or the two signals differ in length.
    """
    s = np.asarray(base_acc, dtype=float)
    p = np.asarray(payload_acc, dtype=float)
    if s.shape != p.shape or s.ndim != 1:
        raise ValueError("base_acc and payload_acc must be 1-D arrays of equal length")
    nperseg = _nperseg(fs, resolution)
    if averages is None:
        averages = s.size // nperseg
        if averages < 1:
            raise ValueError(f"record of {s.size} samples is shorter than one segment ({nperseg})")
    needed = averages * nperseg
    if s.size < needed:
        raise ValueError(f"record of {s.size} samples ({s.size / fs:g} s) is shorter than {averages} "
                         f"segments of {nperseg} samples ({needed / fs:g} s) needed for "
                         f"{resolution} Hz resolution")
    s, p = s[-needed:], p[-needed:]
    kw = dict(fs=fs, window=window, nperseg=nperseg, noverlap=0)
    f, g_ss = sp_signal.welch(s, **kw)
    _, g_sp = sp_signal.csd(s, p, **kw)
    with np.errstate(divide="ignore", invalid="ignore"):
        return f, g_sp / g_ss


def _band_mask(f: np.ndarray, lo: float, hi: float) -> np.ndarray:
    # Inclusive edges with a tolerance, because bin frequencies like 10.0 come from k*fs/n.
    tol = 1e-9 * max(abs(hi), 1.0)
    return (f >= lo - tol) & (f <= hi + tol)


def transmissibility_metrics(f: np.ndarray, T: np.ndarray, peak_f_min: float = 0.4,
                             peak_f_max: float | None = None) -> dict[str, float]:
    """Scalar figures of merit of a transmissibility (Fig. 8 and Table 3 of the paper).

    Returns
    -------
    dict
        ``transmissibility_peak``: max ``|T|`` over the bins with ``f >= peak_f_min`` (default
        0.4 Hz, which skips the DC and first bin at 0.2 Hz resolution, where the mean removal and
        the window leave no information) and ``f <= peak_f_max`` (default: every bin; a record
        band-limited below the grid's Nyquist has no ground motion above its band, where |T| is
        noise over nothing); ``transmissibility_peak_freq`` [Hz]: where it occurs;
        ``transmissibility_rms_1_10hz`` and ``transmissibility_rms_10_30hz``: RMS of ``|T|`` over
        the bins with ``1 <= f <= 10`` and ``10 <= f <= 30`` Hz (edges inclusive), i.e.
        ``sqrt(mean(|T|**2))`` over those bins.
    """
    f = np.asarray(f, dtype=float)
    mag = np.abs(np.asarray(T))
    out: dict[str, float] = {}
    sel = np.flatnonzero((f >= peak_f_min) & (f <= (math.inf if peak_f_max is None else peak_f_max)))
    if sel.size == 0 or np.all(np.isnan(mag[sel])):
        out["transmissibility_peak"] = math.nan
        out["transmissibility_peak_freq"] = math.nan
    else:
        k = sel[np.nanargmax(mag[sel])]
        out["transmissibility_peak"] = float(mag[k])
        out["transmissibility_peak_freq"] = float(f[k])
    for name, lo, hi in (("transmissibility_rms_1_10hz", 1.0, 10.0),
                         ("transmissibility_rms_10_30hz", 10.0, 30.0)):
        m = _band_mask(f, lo, hi)
        out[name] = float(np.sqrt(np.mean(mag[m] ** 2))) if m.any() else math.nan
    return out


def settling_time(t: np.ndarray, y: np.ndarray, fraction: float = 0.02, event_time: float = 0.0,
                  final_value: float = 0.0, reference: float | None = None) -> float:
    """Settling time [s] of a response after an event (the paper's 2 % settling time, footnote 4).

    Definition used: let ``e(t) = |y(t) - final_value|`` for ``t >= event_time`` and
    ``band = fraction * reference``, where ``reference`` defaults to the peak of ``e`` after the
    event. The settling time is the instant after which ``e`` stays ``<= band`` to the end of
    the record, measured from ``event_time``. For an impulse response (a hammer blow) the final
    value is the rest position 0, so the band is ``fraction`` (2 %) of the peak excursion; for a
    step response pass the final value and ``reference = |step size|``.

    The instant is linearly interpolated between the last sample outside the band and the next
    one (so the result is not quantised to the sample period).

    Returns
    -------
    float
        Seconds from ``event_time``; 0.0 if ``e`` never leaves the band; ``nan`` if the last sample
        is still outside the band (it does not settle within the record) or no sample follows
        the event.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError("t and y must be 1-D arrays of equal length")
    after = t >= event_time
    if not after.any():
        return math.nan
    ta = t[after]
    e = np.abs(y[after] - final_value)
    ref = float(np.max(e)) if reference is None else float(reference)
    band = fraction * ref
    outside = np.flatnonzero(e > band)
    if outside.size == 0:
        return 0.0
    k = int(outside[-1])
    if k == e.size - 1:
        return math.nan
    # e[k] > band >= e[k+1]: interpolate the crossing.
    s = (e[k] - band) / (e[k] - e[k + 1])
    return float(ta[k] + s * (ta[k + 1] - ta[k]) - event_time)


def offline_H(vc_prime: np.ndarray, acc: np.ndarray, fs: float, mbar_p: float, window_length: int = 11,
              polyorder: int = 3, alignment: Literal["tde", "interval", "sample"] = "tde") -> np.ndarray:
    """The real uncertainty H of eq. (30), evaluated off line: ``H = V'_c - M' * jerk``.

    The jerk (payload acceleration derivative) comes from Savitzky-Golay smoothing
    (``scipy.signal.savgol_filter``), the "sophisticated off-line scheme" of the paper, instead
    of the controller's raw backward difference. The default window (11 samples, cubic) passes
    signals up to about fs/25 with less than 1 % error.

    Timing: ``vc_prime[k]`` is computed at sample ``k`` and held over ``[t_k, t_{k+1}]``; the
    controller's TDE computed at sample k, ``Hhat[k] = V'_c[k-1] - M' (a[k] - a[k-1]) fs``, uses
    the mean jerk over the previous interval ``[t_{k-1}, t_k]``, so it estimates H on that
    interval. ``alignment`` says which instant ``H[k]`` refers to:

    * ``"tde"`` (default): ``H[k] = vc_prime[k-1] - mbar_p * J[k-1]``, the value that ``Hhat[k]``
      estimates, so ``tde_error_ratio(H, Hhat)`` compares sample by sample; ``H[0]`` is nan
      (nothing precedes it).
    * ``"interval"``: ``H[k] = vc_prime[k] - mbar_p * J[k]``, H on the interval over which
      ``vc_prime[k]`` acts (``"tde"`` shifted back by one sample; compare with
      ``tde_error_ratio(H, Hhat, lag=1)``). The last sample repeats ``J`` of the one before.
    * ``"sample"``: ``H[k] = vc_prime[k] - mbar_p * jerk(t_k)``, eq. (30) read sample by sample,
      with the Savitzky-Golay derivative at ``t_k``.

    ``J[k] = (s[k+1] - s[k]) * fs`` is the mean jerk over ``[t_k, t_{k+1}]`` of the
    Savitzky-Golay-smoothed acceleration ``s = savgol_filter(acc, window_length, polyorder)``:
    the quantity the controller's backward difference measures, without its noise.

    Parameters
    ----------
    vc_prime : ndarray
        V'_c of eq. (23) [V] per sample.
    acc : ndarray
        Payload acceleration [m/s2] per sample (or the sensor voltage, with ``mbar_p`` in the
        matching unit).
    fs : float
        Sample rate [Hz] (1/L).
    mbar_p : float
        M-bar' of eq. (23) [V/(m/s3)].
    window_length, polyorder : int
        Savitzky-Golay window (odd, samples) and polynomial order.

    Returns
    -------
    ndarray
        H [V], same length as the inputs.
    """
    vc = np.asarray(vc_prime, dtype=float)
    a = np.asarray(acc, dtype=float)
    if vc.shape != a.shape or vc.ndim != 1:
        raise ValueError("vc_prime and acc must be 1-D arrays of equal length")
    if alignment not in ("tde", "interval", "sample"):
        raise ValueError("alignment must be 'tde', 'interval' or 'sample'")
    if alignment == "sample":
        jerk = sp_signal.savgol_filter(a, window_length, polyorder, deriv=1, delta=1.0 / fs)
        return vc - mbar_p * jerk
    # The mean jerk over [t_k, t_k+1] is the difference of the smoothed acceleration, exactly
    # the quantity the controller's backward difference measures, minus the noise.
    smooth = sp_signal.savgol_filter(a, window_length, polyorder, deriv=0)
    mean_jerk = np.diff(smooth) * fs
    h_interval = vc - mbar_p * np.concatenate([mean_jerk, mean_jerk[-1:]])
    if alignment == "interval":
        return h_interval
    return np.concatenate([[np.nan], h_interval[:-1]])


def align_tde(H: np.ndarray, Hhat: np.ndarray, lag: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(H[k], Hhat[k + lag])`` over the samples where both exist.

    ``lag=1`` compares the TDE output at sample k+1 with the H it estimates, H at sample k.
    """
    H = np.asarray(H, dtype=float)
    Hhat = np.asarray(Hhat, dtype=float)
    if H.shape != Hhat.shape or H.ndim != 1:
        raise ValueError("H and Hhat must be 1-D arrays of equal length")
    if lag < 0:
        raise ValueError("lag must be >= 0")
    n = H.size - lag
    return H[:n], Hhat[lag:lag + n]


def tde_error_ratio(H: np.ndarray, Hhat: np.ndarray, lag: int = 0) -> float:
    """TDE error ratio ``rms(H - Hhat) / rms(H)`` [1] (section 4.3; 0.0312 in the paper).

    ``Hhat[k + lag]`` is compared with ``H[k]`` (see :func:`align_tde`). With :func:`offline_H`'s
    default ``alignment="tde"`` and the controller's ``Hhat`` output sampled per step, ``lag=0``
    is right; with ``alignment="interval"`` use ``lag=1``. Samples where either is nan are
    ignored.
    """
    h, hh = align_tde(H, Hhat, lag)
    ok = np.isfinite(h) & np.isfinite(hh)
    den = rms(h[ok])
    return math.nan if den == 0 else rms(h[ok] - hh[ok]) / den


def third_octave_centers(f_min: float = 1.0, f_max: float = 100.0) -> np.ndarray:
    """Exact IEC 61260 base-10 1/3-octave centre frequencies ``10**(n/10)`` [Hz] in [f_min, f_max].

    The nominal labels 1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8, 10, ... round these by up to
    1.3 %, so the limits are widened by 1.5 %: ``f_min=4`` includes the 3.98 Hz ("4 Hz") band and
    ``f_max=31.5`` the 31.62 Hz one.
    """
    n_lo = math.ceil(10 * math.log10(f_min / 1.015))
    n_hi = math.floor(10 * math.log10(f_max * 1.015))
    return 10.0 ** (np.arange(n_lo, n_hi + 1) / 10.0)


def third_octave_levels(x: np.ndarray, fs: float, f_min: float = 1.0, f_max: float = 100.0,
                        resolution: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """RMS of ``x`` in each 1/3-octave band (IEC 61260 base-10 bands), from a Welch PSD.

    Bands have exact centres ``f_c = 10**(n/10)`` Hz (:func:`third_octave_centers`) and edges
    ``f_c * 10**(-1/20)`` to ``f_c * 10**(1/20)``. The band rms is
    ``sqrt(integral of Pxx over the band)``, with ``Pxx`` the one-sided density Welch PSD
    (``scipy.signal.welch``, Hann window, 50 % overlap, mean removed) and each PSD bin taken as
    covering ``[f_k - df/2, f_k + df/2]`` and weighted by the fraction of it inside the band, so
    the bands tile the spectrum without gaps or double counting. This is an FFT synthesis of the
    band filters (ideal, brick-wall bands), not a time-domain filter bank.

    Parameters
    ----------
    x : ndarray
        Signal (unit U; ground or payload velocity in m/s for Fig. 7), sampled at ``fs`` [Hz].
    f_min, f_max : float
        Range of band centres [Hz].
    resolution : float, optional
        Welch frequency resolution [Hz]. Default: a quarter of the narrowest band's width
        (0.058 Hz for f_min = 1 Hz), limited by the record length (one segment of the whole
        record when it is shorter).

    Returns
    -------
    f_center : ndarray
        Exact band centres [Hz].
    rms : ndarray
        Band rms values [U].
    """
    x = np.asarray(x, dtype=float)
    centers = third_octave_centers(f_min, f_max)
    if centers.size == 0:
        raise ValueError("no 1/3-octave band centre in [f_min, f_max]")
    lo_edges = centers * 10 ** (-1 / 20)
    hi_edges = centers * 10 ** (1 / 20)
    if hi_edges[-1] > fs / 2:
        raise ValueError(f"band at {centers[-1]:.4g} Hz reaches beyond the Nyquist frequency {fs / 2} Hz")
    if resolution is None:
        resolution = (hi_edges[0] - lo_edges[0]) / 4
    nperseg = min(_nperseg(fs, resolution), x.size)
    f, pxx = sp_signal.welch(x, fs=fs, window="hann", nperseg=nperseg)
    df = f[1] - f[0]
    bin_lo = f - df / 2
    bin_hi = f + df / 2
    # overlap[i, k]: Hz of bin k inside band i
    overlap = np.clip(np.minimum(hi_edges[:, None], bin_hi[None, :])
                      - np.maximum(lo_edges[:, None], bin_lo[None, :]), 0.0, None)
    return centers, np.sqrt(overlap @ pxx)
