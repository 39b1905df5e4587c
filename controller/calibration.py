"""IMU noise calibration (Attia et al. 2018, Section 3): bias and noise variance at rest.

With every input at zero the plant sits still, so each IMU channel reads its bias (the vertical
accelerometer's includes gravity, +9.81 m/s^2) plus white noise. The mean and the unbiased sample
variance are all there is to it (numpy); nothing here is hand-rolled beyond the input checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Channel names of the controller's three measured outputs.
OUTPUT_NAMES = ("az", "q", "p")


@dataclass(frozen=True)
class NoiseCalibration:
    """Bias and noise variance of the three measured IMU outputs ``[az, q, p]``.

    Attributes
    ----------
    bias : ndarray, shape (3,)
        Mean reading at rest: m/s^2 (az, gravity included, ~ +9.81), rad/s (pitch rate q),
        rad/s (roll rate p).
    variance : ndarray, shape (3,)
        Noise variance per sample: (m/s^2)^2, (rad/s)^2, (rad/s)^2. Feeds the Kalman filter's
        measurement covariance ``R = diag(variance)``.
    n_samples : int
        Number of samples the estimate used.
    """

    bias: FloatArray
    variance: FloatArray
    n_samples: int

    @property
    def std(self) -> FloatArray:
        """Noise standard deviation per sample, shape (3,)."""
        return np.sqrt(self.variance)

    def bias_std_error(self) -> FloatArray:
        """Standard error of :attr:`bias`, shape (3,) (white noise assumed)."""
        return np.sqrt(self.variance / self.n_samples)

    def remove_bias(self, y: FloatArray) -> FloatArray:
        """``y - bias`` for samples ``y`` of shape (N, 3) or (3,)."""
        return np.asarray(y, dtype=float) - self.bias


def check_samples(samples: object, name: str = "samples", n_channels: int = 3) -> FloatArray:
    """Coerce to a finite float array of shape (N, n_channels), N >= 2, or raise ValueError."""
    a = np.asarray(samples, dtype=float)
    if a.ndim != 2 or a.shape[1] != n_channels:
        raise ValueError(f"{name} of shape {a.shape}: expected (N, {n_channels})")
    if a.shape[0] < 2:
        raise ValueError(f"{name} with {a.shape[0]} rows: expected at least 2 samples")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite values, found NaN or inf")
    return a


def calibrate(samples: FloatArray) -> NoiseCalibration:
    """Estimate bias and noise variance from IMU samples taken with all inputs at zero.

    Parameters
    ----------
    samples : ndarray, shape (N, 3)
        Measured outputs ``[az, q, p]`` (m/s^2, rad/s, rad/s), one row per tick, N >= 2.
        The plant must be at rest (no excitation, transients decayed).

    Returns
    -------
    NoiseCalibration
        ``bias`` = column means, ``variance`` = unbiased sample variance (ddof=1).
    """
    a = check_samples(samples)
    return NoiseCalibration(
        bias=a.mean(axis=0), variance=a.var(axis=0, ddof=1), n_samples=int(a.shape[0])
    )
