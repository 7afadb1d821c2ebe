"""Disturbance sources: impulses, kinematic consistency, seeding, levels, CSV input, VC curves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, signal

from pvi_cosim.analysis import spectra as analysis
from pvi_cosim.signals import sources as signals


def _grid(duration: float, dt: float) -> np.ndarray:
    return np.arange(int(round(duration / dt)) + 1) * dt


# ---------------------------------------------------------------------------------------------
# Hammer


def test_hammer_step_average_delivers_exact_impulse_for_short_offgrid_pulses():
    dt = 1e-3
    t = _grid(1.0, dt)
    # 3.7 steps wide, starting between grid points; the two pulses overlap.
    hammer = signals.Hammer(amplitude=-120.0, width=3.7e-3, times=[0.10037, 0.1021, 0.5])
    expected = 3 * (-120.0) * 2 * 3.7e-3 / math.pi
    assert hammer.impulse == pytest.approx(-120.0 * 2 * 3.7e-3 / math.pi)
    f = hammer.force(t)  # default: step average
    assert np.sum(f) * dt == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(f, hammer.step_average(t, dt))
    # The mean over a step never exceeds the peak, and the force is zero away from the pulses.
    assert np.min(f) >= 2 * -120.0 and np.all(f[t > 0.51] == 0) and np.all(f[t < 0.1] == 0)
    # Sampling the pulse at grid points and holding it (ZOH) does not give the impulse exactly.
    point = signals.Hammer(-120.0, 3.7e-3, [0.10037, 0.1021, 0.5], hold="sample")
    assert abs(np.sum(point.force(t)) * dt / expected - 1) > 1e-3


def test_hammer_point_form_integrates_to_impulse():
    hammer = signals.Hammer(amplitude=50.0, width=0.01, times=[0.02])
    t = np.linspace(0, 0.05, 500_001)
    f = hammer.force_at(t)
    assert integrate.trapezoid(f, t) == pytest.approx(50.0 * 2 * 0.01 / math.pi, rel=1e-8)
    assert f.max() == pytest.approx(50.0, rel=1e-8)
    assert t[np.argmax(f)] == pytest.approx(0.025, abs=1e-6)
    # A single-sample grid needs dt.
    assert signals.Hammer(50.0, 0.01, [0.0]).force(np.array([0.0]), dt=0.01)[0] == pytest.approx(
        50.0 * 2 / math.pi)


def test_hammer_rejects_bad_parameters():
    with pytest.raises(ValueError):
        signals.Hammer(1.0, 0.0, [0.0])
    with pytest.raises(ValueError):
        signals.Hammer(1.0, 0.01, [0.0], hold="peak")


# ---------------------------------------------------------------------------------------------
# Kinematic consistency of the ground motions


def _csv_file(tmp_path, fs_rec=2000.0, duration=20.0):
    t = np.arange(0, duration, 1 / fs_rec)
    rng = np.random.default_rng(5)
    # A 5 Hz line plus noise band-limited to 2-50 Hz, like a real ground record.
    sos = signal.butter(4, [2.0, 50.0], btype="bandpass", fs=fs_rec, output="sos")
    noise = signal.sosfiltfilt(sos, rng.standard_normal(t.size))
    acc_g = 1e-4 * np.sin(2 * np.pi * 5 * t) + 2e-5 * noise / np.std(noise)
    path = tmp_path / "ground.csv"
    np.savetxt(path, np.column_stack([t, acc_g, -acc_g]), delimiter=",", header="time,acc_g,other",
               comments="")
    return path, t, acc_g


@pytest.fixture
def sources(tmp_path):
    path, _, _ = _csv_file(tmp_path, duration=25.0)  # longer than the 20 s grid: no end step
    return {
        "band_limited": signals.BandLimitedRandom(1.0, 30.0, 12.5e-6, seed=3),
        "band_limited_accel": signals.BandLimitedRandom(2.0, 40.0, 1e-3, seed=3, level_kind="accel_rms",
                                                        flat="velocity"),
        "jumping": signals.Jumping(seed=2),
        "csv": signals.CsvRecord(path, "time", "acc_g", scale=9.80665, f_min=0.5),
    }


@pytest.mark.parametrize("name", ["band_limited", "band_limited_accel", "jumping", "csv"])
def test_base_motion_is_kinematically_consistent(sources, name):
    dt = 2.5e-4
    t = _grid(20.0, dt)
    m = sources[name].base_motion(t)
    assert m.x.shape == m.v.shape == m.a.shape == t.shape
    # v is the time integral of a and x that of v: check with the cumulative trapezoid rule
    # (error ~ (omega dt)^2/12, below 2e-4 here for content up to 40 Hz) ...
    v_int = m.v[0] + integrate.cumulative_trapezoid(m.a, t, initial=0.0)
    x_int = m.x[0] + integrate.cumulative_trapezoid(m.v, t, initial=0.0)
    assert np.max(np.abs(v_int - m.v)) < 1e-3 * np.max(np.abs(m.v))
    assert np.max(np.abs(x_int - m.x)) < 1e-3 * np.max(np.abs(m.x))
    # ... and the other way round with central differences (a CSV record cut by the grid has
    # steps at the grid ends, where the spectral integral shows some Gibbs ringing).
    interior = slice(20, -20)
    assert np.max(np.abs(np.gradient(m.v, dt)[interior] - m.a[interior])) < 2e-3 * np.max(np.abs(m.a))
    assert np.max(np.abs(np.gradient(m.x, dt)[interior] - m.v[interior])) < 2e-3 * np.max(np.abs(m.v))
    # Zero mean and no drift: mean ~0, no trend across the record.
    for sig in (m.x, m.v):
        rms = analysis.rms(sig)
        assert abs(np.mean(sig)) < 0.05 * rms
        slope = np.polyfit(t, sig, 1)[0]
        assert abs(slope) * t[-1] < 0.2 * rms
        quarter = len(sig) // 4
        assert analysis.rms(sig[-quarter:]) < 3 * analysis.rms(sig[:quarter]) + 1e-30


@pytest.mark.parametrize("name", ["band_limited", "jumping"])
def test_seeding(sources, name):
    t = _grid(10.0, 1e-3)
    src = sources[name]
    a1 = src.base_motion(t).a
    a2 = type(src)(**{**src.__dict__}).base_motion(t).a
    np.testing.assert_array_equal(a1, a2)
    other = type(src)(**{**src.__dict__, "seed": src.seed + 1}).base_motion(t).a
    assert np.max(np.abs(other - a1)) > 0.1 * np.max(np.abs(a1))


# ---------------------------------------------------------------------------------------------
# Levels and spectra


@pytest.mark.parametrize("kind", ["velocity_rms", "accel_rms"])
@pytest.mark.parametrize("flat", ["accel", "velocity"])
def test_band_limited_level_and_band(kind, flat):
    fs = 1000.0
    t = _grid(60.0, 1 / fs)
    src = signals.BandLimitedRandom(f_low=4.0, f_high=30.0, level=2e-5, seed=7, level_kind=kind, flat=flat)
    m = src.base_motion(t)
    q = m.v if kind == "velocity_rms" else m.a
    assert analysis.rms(q) == pytest.approx(2e-5, rel=1e-12)
    # Spectrum confined to the band: < 0.1 % of the power outside it (Hann leakage allowance).
    f, p = signal.welch(m.a, fs=fs, nperseg=10_000)
    inside = (f >= 4.0 - 0.3) & (f <= 30.0 + 0.3)
    assert p[~inside].sum() < 1e-3 * p.sum()
    # Flatness in the chosen quantity: the upper and lower halves of the band carry equal power
    # density of that quantity.
    w = 2 * np.pi * f
    dens = p if flat == "accel" else p / np.where(w > 0, w, 1) ** 2
    lo = dens[(f >= 6) & (f <= 12)].mean()
    hi = dens[(f >= 20) & (f <= 28)].mean()
    assert hi / lo == pytest.approx(1.0, rel=0.15)


def test_band_limited_rejects_band_above_nyquist():
    with pytest.raises(ValueError, match="Nyquist"):
        signals.BandLimitedRandom(1.0, 600.0, 1e-5).base_motion(_grid(1.0, 1e-3))


def test_jumping_third_octave_velocity_is_about_vc_c():
    fs = 1000.0
    t = _grid(120.0, 1 / fs)
    m = signals.Jumping().base_motion(t)
    fc, lv = analysis.third_octave_levels(m.v, fs, 4.0, 31.5)
    vc_c = signals.VC_CURVES["VC-C"]
    assert len(fc) == 10  # 4 .. 31.5 Hz
    assert np.all(lv > 0.4 * vc_c) and np.all(lv < 1.25 * vc_c)
    assert 0.7 * vc_c < lv.max() < 1.25 * vc_c
    # The jumping frequency shows as a line: the 2 Hz band stands above its neighbours.
    fc2, lv2 = analysis.third_octave_levels(m.v, fs, 1.5, 2.6)
    assert lv2[1] > 1.3 * max(lv2[0], lv2[2])


def test_jumping_ground_rests_before_first_impact_and_peak_velocity():
    t = _grid(3.0, 1e-3)
    src = signals.Jumping(first=1.0, jitter=0.0, amplitude_spread=0.0, interval=10.0)
    m = src.base_motion(t)
    before = t < 0.95
    assert np.max(np.abs(m.v[before])) < 0.02 * src.peak_velocity
    assert np.max(np.abs(m.v)) == pytest.approx(src.peak_velocity, rel=1e-6)
    times, amps = src.impact_times(t)
    np.testing.assert_allclose(times, [1.0]) and np.testing.assert_allclose(amps, [1.0])


# ---------------------------------------------------------------------------------------------
# CSV input


def test_csv_round_trip(tmp_path):
    path, t_rec, acc_g = _csv_file(tmp_path)
    t = _grid(19.0, 1e-3)
    m = signals.CsvRecord(path, time_column="time", accel_column="acc_g", scale=9.80665).base_motion(t)
    # The 5 Hz line survives anti-alias filtering, resampling and the 0.1 Hz high-pass.
    ref = 9.80665 * 1e-4 * np.sin(2 * np.pi * 5 * t)
    f, pa = signal.csd(m.a, ref, fs=1000.0, nperseg=4000)
    _, pr = signal.welch(ref, fs=1000.0, nperseg=4000)
    k = int(np.argmin(np.abs(f - 5.0)))
    assert abs(pa[k] / pr[k]) == pytest.approx(1.0, rel=0.01)
    # The grid samples follow the file where the file is sampled on the grid (every 2nd row).
    interior = slice(2000, -2000)
    np.testing.assert_allclose(m.a[interior], 9.80665 * acc_g[::2][: t.size][interior],
                               atol=0.02 * 9.80665 * 1e-4)
    # Columns by index, the same data.
    m2 = signals.CsvRecord(path, 0, 1, scale=9.80665).base_motion(t)
    np.testing.assert_array_equal(m.a, m2.a)
    with pytest.raises(ValueError, match="no column"):
        signals.CsvRecord(path, "time", "missing").read()


# ---------------------------------------------------------------------------------------------
# Sums, entry points, fade-in, grid checks


def test_sums_and_entry_points():
    t = _grid(5.0, 1e-3)
    b1 = signals.BandLimitedRandom(1.0, 30.0, 1e-5, seed=1)
    b2 = signals.BandLimitedRandom(2.0, 20.0, 2e-5, seed=2)
    h = signals.Hammer(10.0, 0.01, [1.0])
    total = signals.evaluate_base_motion([b1, signals.Sum([b2, h])], t)
    np.testing.assert_allclose(total.a, b1.base_motion(t).a + b2.base_motion(t).a)
    np.testing.assert_allclose(signals.evaluate_force([b1, signals.Sum([h, h])], t), 2 * h.force(t))
    assert np.all(signals.evaluate_base_motion(None, t).x == 0)
    assert np.all(signals.evaluate_force([], t) == 0)
    np.testing.assert_allclose(signals.evaluate_force(h, t), h.force(t))


def test_fade_in_starts_at_rest_and_stays_consistent():
    dt = 2.5e-4
    t = _grid(10.0, dt)
    src = signals.BandLimitedRandom(1.0, 30.0, 1e-5, seed=4)
    raw = src.base_motion(t)
    m = signals.evaluate_base_motion(src, t, fade=2.0)
    assert m.x[0] == m.v[0] == m.a[0] == 0.0
    after = t >= 2.0
    np.testing.assert_allclose(m.x[after], raw.x[after])
    v_int = integrate.cumulative_trapezoid(m.a, t, initial=0.0)
    x_int = integrate.cumulative_trapezoid(m.v, t, initial=0.0)
    assert np.max(np.abs(v_int - m.v)) < 1e-3 * np.max(np.abs(m.v))
    assert np.max(np.abs(x_int - m.x)) < 1e-3 * np.max(np.abs(m.x))


def test_non_uniform_grid_is_rejected():
    t = np.array([0.0, 0.001, 0.003, 0.004])
    with pytest.raises(ValueError, match="uniform"):
        signals.BandLimitedRandom(1.0, 30.0, 1e-5).base_motion(t)


# ---------------------------------------------------------------------------------------------
# VC curves


def test_vc_curves():
    assert signals.VC_CURVES == {"VC-A": 50e-6, "VC-B": 25e-6, "VC-C": 12.5e-6, "VC-D": 6.25e-6,
                                 "VC-E": 3.12e-6}
    f = np.array([1.0, 2.0, 4.0, 5.0, 8.0, 10.0, 80.0, 100.0])
    np.testing.assert_allclose(signals.vc_curve("VC-C", f)[:7], 12.5e-6)
    assert math.isnan(signals.vc_curve("VC-C", f)[7])
    a = signals.vc_curve("VC-A", f)
    assert math.isnan(a[0]) and math.isnan(a[1])
    # 4-8 Hz: constant acceleration 2 pi 8 Hz * 50 um/s (about 260 micro-g).
    np.testing.assert_allclose(2 * np.pi * f[2:5] * a[2:5], 2 * np.pi * 8 * 50e-6)
    assert 2 * np.pi * 8 * 50e-6 / 9.80665 == pytest.approx(260e-6, rel=0.02)
    np.testing.assert_allclose(a[4:7], 50e-6)
    np.testing.assert_allclose(signals.vc_curve("vc-b", f, legacy_shape=False)[:7], 25e-6)
    np.testing.assert_allclose(signals.vc_curve("VCE", [10.0]), 3.12e-6)
    with pytest.raises(ValueError):
        signals.vc_curve("VC-Z", f)
