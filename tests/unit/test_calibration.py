"""Noise calibration: bias (gravity included) and variance from samples at rest."""

import numpy as np
import pytest

from controller.calibration import calibrate


def test_bias_and_variance_within_statistical_bounds() -> None:
    rng = np.random.default_rng(3)
    n = 20000
    bias = np.array([9.81, 2e-3, -1e-3])
    std = np.array([0.0093, 1.38e-3, 1.38e-3])
    cal = calibrate(bias + std * rng.standard_normal((n, 3)))
    assert cal.n_samples == n
    assert np.all(np.abs(cal.bias - bias) < 4 * std / np.sqrt(n))
    # Relative std of a sample variance: sqrt(2 / (n - 1)).
    assert np.all(np.abs(cal.variance / std**2 - 1) < 4 * np.sqrt(2 / n))
    assert np.allclose(cal.remove_bias(cal.bias), 0.0)


@pytest.mark.parametrize("bad", [np.zeros((10, 2)), np.zeros((1, 3)), np.full((5, 3), np.nan)])
def test_bad_samples_raise(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="samples"):
        calibrate(bad)
