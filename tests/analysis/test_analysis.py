"""Figures of merit checked against signals whose answers are known analytically."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from pvi_cosim.analysis import spectra as analysis

# Base-excited spring-mass-damper: natural frequency 4 Hz, damping ratio 0.05.
FN, ZETA = 4.0, 0.05
WN = 2 * np.pi * FN


def _T_analytic(f: np.ndarray) -> np.ndarray:
    s = 2j * np.pi * f
    return (2 * ZETA * WN * s + WN**2) / (s**2 + 2 * ZETA * WN * s + WN**2)


def _filtered_noise(fs: float, n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """White base acceleration and the payload acceleration of the 4 Hz isolator."""
    rng = np.random.default_rng(seed)
    base = rng.standard_normal(n)
    b, a, _ = signal.cont2discrete(([2 * ZETA * WN, WN**2], [1, 2 * ZETA * WN, WN**2]), 1 / fs,
                                   method="bilinear")
    return base, signal.lfilter(np.ravel(b), a, base)


@pytest.fixture(scope="module")
def isolator_record() -> tuple[float, np.ndarray, np.ndarray]:
    fs = 1000.0
    base, payload = _filtered_noise(fs, int(fs * 5 * 52))  # 50 segments of 5 s and some spare
    return fs, base, payload


def test_transmissibility_recovers_known_system_away_from_resonance(isolator_record):
    fs, base, payload = isolator_record
    f, T = analysis.transmissibility(base, payload, fs)
    assert np.iscomplexobj(T)
    assert f[1] - f[0] == pytest.approx(0.2)
    away = ((f >= 0.6) & (f <= 2.5)) | ((f >= 6.0) & (f <= 40.0))
    rel = np.abs(np.abs(T[away]) / np.abs(_T_analytic(f[away])) - 1)
    assert rel.max() < 0.03
    # The phase is recovered too (the estimator is G_SP/G_SS, not its conjugate).
    ph = np.angle(T[away] / _T_analytic(f[away]))
    assert np.max(np.abs(ph)) < 0.05


def test_transmissibility_peak_read_in_0p2hz_bins(isolator_record):
    fs, base, payload = isolator_record
    f, T = analysis.transmissibility(base, payload, fs)
    m = analysis.transmissibility_metrics(f, T)
    assert m["transmissibility_peak_freq"] == pytest.approx(FN, abs=0.2 + 1e-9)
    true_peak = np.abs(_T_analytic(np.linspace(3.5, 4.5, 10001))).max()  # about 1/(2 zeta)
    # A 0.2 Hz Hann resolution smears a 0.4 Hz wide resonance: the peak reads low, not high.
    assert 0.75 * true_peak < m["transmissibility_peak"] <= 1.02 * true_peak


def test_transmissibility_uses_last_segments(isolator_record):
    fs, base, payload = isolator_record
    n_seg = int(fs / 0.2)
    garbage = np.random.default_rng(9).standard_normal(10 * n_seg)
    f, T_ref = analysis.transmissibility(base, payload, fs)
    _, T = analysis.transmissibility(np.concatenate([garbage, base]),
                                     np.concatenate([-3 * garbage, payload]), fs)
    np.testing.assert_allclose(T, T_ref, rtol=1e-12, atol=1e-12)


def test_transmissibility_short_record_and_averages_none(isolator_record):
    fs, base, payload = isolator_record
    n_seg = int(fs / 0.2)
    with pytest.raises(ValueError, match="shorter"):
        analysis.transmissibility(base[: 49 * n_seg], payload[: 49 * n_seg], fs)
    f, T = analysis.transmissibility(base[: 20 * n_seg + 7], payload[: 20 * n_seg + 7], fs, averages=None)
    f2, T2 = analysis.transmissibility(base[7: 20 * n_seg + 7], payload[7: 20 * n_seg + 7], fs, averages=20)
    np.testing.assert_allclose(T, T2)
    with pytest.raises(ValueError):
        analysis.transmissibility(base[:10], payload[:10], fs, averages=None)


def test_transmissibility_metrics_definitions():
    f = np.arange(0, 50.0001, 0.2)
    T = f.astype(complex)
    T[0] = 1e3  # a DC artefact must not count as the peak
    T[1] = 1e3  # nor the 0.2 Hz bin
    m = analysis.transmissibility_metrics(f, T)
    assert m["transmissibility_peak"] == pytest.approx(50.0)
    assert m["transmissibility_peak_freq"] == pytest.approx(50.0)
    band = np.arange(5, 51) * 0.2  # 1.0 .. 10.0 inclusive
    assert m["transmissibility_rms_1_10hz"] == pytest.approx(np.sqrt(np.mean(band**2)))
    band = np.arange(50, 151) * 0.2  # 10.0 .. 30.0 inclusive
    assert m["transmissibility_rms_10_30hz"] == pytest.approx(np.sqrt(np.mean(band**2)))


def _decaying_sine(sigma: float, w: float, t: np.ndarray) -> np.ndarray:
    return np.exp(-sigma * t) * np.sin(w * t)


def test_settling_time_of_decaying_sinusoid():
    sigma, w = 1.0, 2 * np.pi * 5
    t = np.arange(0, 10, 1e-4)
    y = _decaying_sine(sigma, w, t)
    ts = analysis.settling_time(t, y)
    period = 2 * np.pi / w
    # The paper's definition: |y| <= 2 % of its peak for good. The envelope e^{-sigma t} crosses
    # 2 % at ln(1/0.02)/sigma; the last oscillation peak above the band lies within one period.
    assert abs(ts - math.log(1 / 0.02) / sigma) < period
    # Tighter: with the actual peak excursion, the crossing lies within half a period before the
    # envelope's crossing (|sin| < 1 there).
    t_env = math.log(1 / (0.02 * np.abs(y).max())) / sigma
    assert t_env - period / 2 < ts <= t_env + 1e-3


def test_settling_time_event_time_reference_and_nan():
    sigma, w = 2.0, 2 * np.pi * 3
    dt = 1e-4
    t = np.arange(0, 8, dt)
    y = np.where(t >= 1.5, _decaying_sine(sigma, w, t - 1.5), 0.0)
    y = y + 0.7  # rest position 0.7
    ts0 = analysis.settling_time(t[: len(t) - 15000], y[:-15000] - 0.7)
    ts = analysis.settling_time(t, y, event_time=1.5, final_value=0.7)
    assert ts == pytest.approx(ts0 - 1.5, abs=2 * dt)
    # An explicit larger reference widens the band, so settling comes earlier.
    assert analysis.settling_time(t, y, event_time=1.5, final_value=0.7, reference=10.0) < ts
    # A record that ends before settling gives nan; one that never leaves the band gives 0.
    # (cut at an oscillation peak 13/12 s after the event, where |y - 0.7| is ~13 % of the peak)
    cut = int(round((1.5 + 13 / 12) / dt)) + 1
    assert math.isnan(analysis.settling_time(t[:cut], y[:cut], event_time=1.5, final_value=0.7))
    assert analysis.settling_time(t, np.full_like(t, 0.7), final_value=0.7) == 0.0


def test_third_octave_levels_of_pure_tones():
    fs = 1000.0
    t = np.arange(0, 60, 1 / fs)
    amp = 2.0
    # A tone exactly at a band centre puts all its power in that band.
    for n in (10, 13, 6):  # 10 Hz, 19.95 Hz, 3.98 Hz band centres
        fc_tone = 10 ** (n / 10)
        x = amp * np.sin(2 * np.pi * fc_tone * t + 0.3)
        fc, lv = analysis.third_octave_levels(x, fs, 1.0, 100.0)
        k = int(np.argmin(np.abs(fc - fc_tone)))
        assert fc[k] == pytest.approx(fc_tone)
        assert lv[k] == pytest.approx(amp / np.sqrt(2), rel=0.01)
        others = np.delete(lv, k)
        assert others.max() < 0.01 * amp


def test_third_octave_centres_and_parseval():
    fc = analysis.third_octave_centers(1.0, 100.0)
    assert len(fc) == 21
    assert fc[0] == pytest.approx(1.0) and fc[-1] == pytest.approx(100.0)
    np.testing.assert_allclose(fc[1:] / fc[:-1], 10**0.1)
    # Bands tile the spectrum: the band powers of white noise add up to its power in the range.
    fs = 1000.0
    x = np.random.default_rng(3).standard_normal(int(120 * fs))
    _, lv = analysis.third_octave_levels(x, fs, 1.0, 100.0)
    f_lo, f_hi = 10 ** (-1 / 20), 100 * 10 ** (1 / 20)
    expected = np.var(x) * (f_hi - f_lo) / (fs / 2)
    assert np.sum(lv**2) == pytest.approx(expected, rel=0.03)


def test_psd_and_rms_of_white_noise():
    fs = 500.0
    x = 3.0 * np.random.default_rng(4).standard_normal(100_000)
    f, p = analysis.psd(x, fs, resolution=1.0)
    assert f[1] - f[0] == pytest.approx(1.0)
    assert np.mean(p[5:-5]) == pytest.approx(2 * 9.0 / fs, rel=0.03)
    assert analysis.rms(x) == pytest.approx(3.0, rel=0.01)
    assert analysis.rms([3.0, -4.0]) == pytest.approx(math.sqrt(12.5))
    with pytest.raises(ValueError):
        analysis.psd(x[:100], fs, resolution=1.0)


def test_tde_error_ratio_of_known_signals():
    t = np.arange(0, 2, 1e-3)
    H = np.sin(2 * np.pi * 5 * t)
    Hhat = H + 0.03 * np.cos(2 * np.pi * 7 * t)  # orthogonal over whole periods
    assert analysis.tde_error_ratio(H, Hhat) == pytest.approx(0.03, rel=1e-6)
    assert analysis.tde_error_ratio(H, H) == 0.0
    # A one-sample-late estimate: lag=1 pairs it with what it estimates.
    late = np.concatenate([[0.0], H[:-1]])
    assert analysis.tde_error_ratio(H, late, lag=1) == pytest.approx(0.0, abs=1e-15)
    assert analysis.tde_error_ratio(H, late) > 0.02
    # nan samples (e.g. H[0] of the "tde" alignment) are ignored.
    H_nan = H.copy()
    H_nan[0] = np.nan
    assert analysis.tde_error_ratio(H_nan, Hhat) == pytest.approx(0.03, rel=1e-3)


def test_offline_H_derivative_accuracy_on_sine():
    fs, f0 = 1000.0, 5.0
    w = 2 * np.pi * f0
    t = np.arange(0, 1, 1 / fs)
    acc = np.sin(w * t)
    mbar = 0.04
    H = analysis.offline_H(np.zeros_like(t), acc, fs, mbar, 11, 3, alignment="sample")
    # Interior points are the least-squares cubic's slope; the edges use an end-fitted cubic.
    np.testing.assert_allclose(H[5:-5], -mbar * w * np.cos(w * t[5:-5]), atol=1e-5 * mbar * w)
    np.testing.assert_allclose(H, -mbar * w * np.cos(w * t), atol=1e-4 * mbar * w)
    Hi = analysis.offline_H(np.zeros_like(t), acc, fs, mbar, alignment="interval")
    # "interval": the mean jerk over [t_k, t_k+1], i.e. the exact difference quotient of the sine.
    mean_jerk = (np.sin(w * t[1:]) - np.sin(w * t[:-1])) * fs
    np.testing.assert_allclose(Hi[5:-6], -mbar * mean_jerk[5:-5], atol=1e-5 * mbar * w)
    np.testing.assert_allclose(Hi[:-1], -mbar * mean_jerk, atol=1e-4 * mbar * w)
    Ht = analysis.offline_H(np.zeros_like(t), acc, fs, mbar)
    assert math.isnan(Ht[0])
    np.testing.assert_allclose(Ht[1:], Hi[:-1])


def test_offline_H_alignment_matches_controller_tde():
    fs = 1000.0
    t = np.arange(0, 2, 1 / fs)
    acc = 0.2 * np.sin(2 * np.pi * 5 * t) + 0.05 * np.sin(2 * np.pi * 13 * t)
    vc = 0.5 * np.sin(2 * np.pi * 3 * t + 0.4)
    mbar = 0.04
    # The controller's TDE (eq. 23) at sample k: previous V'_c minus M' times backward-difference jerk.
    hhat = np.full_like(t, np.nan)
    hhat[1:] = vc[:-1] - mbar * np.diff(acc) * fs
    inner = slice(10, -10)  # away from the Savitzky-Golay end fits
    good = analysis.tde_error_ratio(analysis.offline_H(vc, acc, fs, mbar)[inner], hhat[inner])
    bad = analysis.tde_error_ratio(analysis.offline_H(vc, acc, fs, mbar, alignment="sample")[inner],
                                   hhat[inner])
    assert good < 1e-4
    assert bad > 100 * good
    with pytest.raises(ValueError):
        analysis.offline_H(vc, acc, fs, mbar, alignment="middle")
