"""The road-adaptive LQG: the roughness detector, the blend, and the gain on a saved model."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from controller.design import Lqg, RoadAdaptive, physical_design_model, plain_lqg
from controller.runtime import ROUGH_BAND_HZ
from controller.weights import DesignWeights
from fullcar import FullCarParams

RATE = 500.0
NOISE_VAR = np.array([0.0093, 1.38e-3, 1.38e-3]) ** 2


def detector(lo: float = 1e-3, hi: float = 1e-2) -> RoadAdaptive:
    return RoadAdaptive(np.zeros((4, 14)), None, (lo, hi), RATE)


def test_the_detector_is_the_band_passed_moving_mean_square() -> None:
    rng = np.random.default_rng(7)
    az = rng.normal(scale=0.3, size=2000)
    d = detector()
    r = []
    for a in az:
        d.update(a)
        r.append(d.roughness)
    sos = scipy.signal.butter(2, ROUGH_BAND_HZ, btype="band", fs=RATE, output="sos")
    decay = np.exp(-1 / (RATE * 0.25))
    want = scipy.signal.lfilter([1 - decay], [1, -decay], scipy.signal.sosfilt(sos, az) ** 2)
    np.testing.assert_allclose(r, want, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize(("freq_hz", "amp", "alpha"), [(1.0, 3.0, 0.0), (10.0, 0.05, 0.0),
                                                       (10.0, 1.0, 1.0)])
def test_slow_body_motion_is_smooth_and_wheel_hop_band_motion_is_rough(
        freq_hz: float, amp: float, alpha: float) -> None:
    d = detector(1e-2, 1e-1)
    t = np.arange(int(2 * RATE)) / RATE
    for a in amp * np.sin(2 * np.pi * freq_hz * t):
        d.update(a)
    assert d.alpha == pytest.approx(alpha, abs=1e-9)


def test_levels_in_between_blend_in_the_log_and_reset_clears() -> None:
    d = detector(1e-3, 1e-1)
    t = np.arange(int(2 * RATE)) / RATE
    for a in 0.1 * np.sqrt(2) * np.sin(2 * np.pi * 10.0 * t):  # band mean square ~1e-2
        d.update(a)
    assert 0.3 < d.alpha < 0.7
    assert d.alpha == pytest.approx(np.log(d.roughness / 1e-3) / np.log(100.0))
    d.reset()
    assert d.alpha == 0.0 and d.roughness == 0.0
    with pytest.raises(ValueError, match="expected 0 < lo < hi"):
        detector(1e-2, 1e-3)


def test_the_blend_is_the_smooth_gain_at_zero_and_the_rough_gain_at_one() -> None:
    model = physical_design_model(FullCarParams(), 1 / RATE)
    smooth = plain_lqg(model, NOISE_VAR, DesignWeights())
    rough = plain_lqg(model, NOISE_VAR, DesignWeights(eta=20.0))
    rng = np.random.default_rng(1)
    ys = rng.normal(scale=[0.2, 0.01, 0.01], size=(300, 3))
    for level, want in ((1e9, smooth), (1e-12, rough)):  # never rough / always rough
        ad = Lqg(kf=smooth.kf, K=smooth.K, force_limit=5000.0, H=smooth.H,
                 rough=RoadAdaptive(rough.K, rough.H, (level, 10 * level), RATE))
        want.reset()
        F = np.zeros(4)
        for y in ys:
            got, ref = ad.on_measurement(y, F), want.on_measurement(y, F)
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-9)
            F = ref
        np.testing.assert_allclose(ad.command(), want.command(), rtol=1e-12, atol=1e-9)
