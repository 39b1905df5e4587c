"""Roads: the corrected bump timing, and ISO 8608 profiles with the right PSD."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from sim.roads import bumpy_road, iso_gd_n0, iso_psd, iso_road, iso_track, make_road

RATE = 500.0


def test_bumpy_timing_and_shape() -> None:
    V, wb = 20.0, 2.68
    r = bumpy_road(V, 4.3, wb, RATE)
    assert r.z.shape == (2150, 4) and r.v.shape == (2150, 4)
    assert r.duration_s == pytest.approx(4.3)
    t = r.t
    starts = [t[np.argmax(r.z[:, i] > 1e-9)] for i in range(4)]
    dt = 1 / RATE
    np.testing.assert_allclose(starts, [0, 1 / V, wb / V, wb / V + 1 / V], atol=1.01 * dt)
    assert r.z[:, 0].max() == pytest.approx(0.1, abs=1e-4)
    # Two full (1 - cos) waves, lasting 2 lambda / V = 2 s, two crests.
    on = t[r.z[:, 0] > 1e-9]
    assert on[-1] - on[0] == pytest.approx(2.0, abs=2.5 * dt)
    crests = scipy.signal.find_peaks(r.z[:, 0])[0]
    assert len(crests) == 2
    np.testing.assert_allclose(t[crests], [0.5, 1.5], atol=dt)
    # Left and right differ (roll), rear = front delayed.
    assert np.abs(r.z[:, 0] - r.z[:, 1]).max() > 0.01


def test_velocity_integrates_exactly_to_height() -> None:
    for r in (bumpy_road(rate_hz=RATE), iso_road("C", rate_hz=RATE, duration=3.0)):
        z = r.z[0] + np.cumsum(r.v, axis=0) / RATE
        np.testing.assert_allclose(z[:-1], r.z[1:], atol=1e-12)


def test_iso_class_values() -> None:
    np.testing.assert_allclose(
        [iso_gd_n0(c) for c in "ABCDEFGH"],
        [16e-6, 64e-6, 256e-6, 1024e-6, 4096e-6, 16384e-6, 65536e-6, 262144e-6],
    )
    with pytest.raises(ValueError, match="'Z'"):
        iso_gd_n0("Z")
    with pytest.raises(ValueError, match="bumpy or iso"):
        make_road("cobbles")


def test_iso_psd_matches_gd() -> None:
    """Welch PSD of a long track against Gd(n) over the band (in log, within 15% on average)."""
    rng = np.random.default_rng(3)
    dx = 0.1
    length = 10000.0
    gd0 = iso_gd_n0("C")
    z = iso_track(int(length / dx), dx, np.zeros(1), gd0, rng)[:, 0]
    n, pxx = scipy.signal.welch(z, fs=1 / dx, nperseg=8192, detrend="constant")
    band = (n > 0.05) & (n < 2.5)
    ratio = pxx[band] / iso_psd(n[band], gd0)
    assert np.exp(np.mean(np.log(ratio))) == pytest.approx(1.0, abs=0.15)
    assert np.all((ratio > 0.4) & (ratio < 2.5))
    # The variance is the PSD's integral over the band (the sqrt(2 Gd dn) factor).
    var = np.trapezoid(iso_psd(np.linspace(0.011, 2.83, 20001), gd0), np.linspace(0.011, 2.83,
                                                                                   20001))
    assert np.var(z) == pytest.approx(var, rel=0.15)


def test_iso_tracks_independent_rear_delayed_seeded() -> None:
    V, wb = 10.0, 2.68
    r = iso_road("C", V, 10.0, wb, RATE, seed=5)
    assert r.name == "iso-C"
    lag = wb / V * RATE  # samples
    k = int(np.ceil(lag))
    # Rear at tick j equals the front at time t_j - tau: interpolate the front there.
    t = r.t
    for front, rear in ((0, 2), (1, 3)):
        zf = np.interp(t[k:] - wb / V, t, r.z[:, front])
        np.testing.assert_allclose(r.z[k:, rear], zf, atol=2e-3 * np.abs(r.z[:, front]).max())
    c = np.corrcoef(np.diff(r.z[:, 0]), np.diff(r.z[:, 1]))[0, 1]
    assert abs(c) < 0.2
    again = iso_road("C", V, 10.0, wb, RATE, seed=5)
    np.testing.assert_array_equal(again.z, r.z)
    assert not np.array_equal(iso_road("C", V, 10.0, wb, RATE, seed=6).z, r.z)
    d = iso_road("D", V, 10.0, wb, RATE, seed=5)
    np.testing.assert_allclose(d.z, 2 * r.z, atol=1e-12)  # 4x the PSD, same phases


def test_bad_road_values() -> None:
    with pytest.raises(ValueError, match="speed"):
        bumpy_road(speed=0.0)
    with pytest.raises(ValueError, match="duration"):
        iso_road("C", duration=-1.0)
