"""The IMU: rigid-body kinematics of the body motion at the IMU's mount, plus noise and bias.

Written here because it is the plant's own sensor model (no library models a car-mounted IMU).

Frames: world x forward, y left, z up; body attitude ``R = Ry(theta) Rx(phi)`` (pitch about +y,
front down for ``theta > 0``; roll about +x, left up for ``phi > 0``; no yaw), as in eq. (3). The
CG moves only vertically (the linear model's heave ``zs``). For the mount ``r = (ex, ey, ez)`` in
the body frame (eq. (5)-(7), with the paper's rotation-matrix errors fixed)::

    omega_b = (phi', theta' cos phi, -theta' sin phi)                    body rates [p, q, r]
    alpha_b = d/dt omega_b
    f_cg    = R^T (0, 0, zs'' + g)                                       specific force at the CG
    f_imu   = f_cg + alpha_b x r + omega_b x (omega_b x r)               tangential + centripetal
    y       = [f_imu, omega_b] + bias + white noise

so ``az`` reads +g at rest and a tilt moves gravity into ``ax = -g sin(theta)`` and
``ay = g sin(phi) cos(theta)`` (what a real accelerometer does; the controller removes gravity as
part of its bias calibration). Angular accelerations are not measured: differentiate the rates.

Noise profiles, white Gaussian, standard deviation per sample scaling with ``sqrt(rate/2)``
(the noise bandwidth is half the sample rate):

- ``realistic``: automotive 6-axis IMU of the ST ASM330LHH class: accelerometer 60 ug/sqrt(Hz),
  gyro 5 mdps/sqrt(Hz): 0.0093 m/s^2 and 1.38e-3 rad/s per sample at 500 Hz.
- ``paper``: accelerometer 0.05 m/s^2 per sample, gyro 7.1e-5 rad/s per sample at 500 Hz
  (0.26 mdps/sqrt(Hz), so that the finite-difference angular acceleration carries the paper's
  0.05 rad/s^2).
- ``none``: no noise (bias still applied unless zero).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

G = 9.81
CHANNELS = ("ax", "ay", "az", "p", "q", "r")
_UG = 1e-6 * G
_MDPS = 1e-3 * math.pi / 180.0
#: Noise densities (accelerometer m/s^2/sqrt(Hz), gyro rad/s/sqrt(Hz)) per profile.
NOISE_DENSITY: dict[str, tuple[float, float]] = {
    "realistic": (60.0 * _UG, 5.0 * _MDPS),
    "paper": (0.05 / math.sqrt(250.0), 7.1e-5 / math.sqrt(250.0)),
    "none": (0.0, 0.0),
}


def noise_sigma(profile: str, rate_hz: float) -> tuple[float, float]:
    """Per-sample standard deviations ``(accel m/s^2, gyro rad/s)`` of a profile at a rate.

    ``sigma = density * sqrt(rate_hz / 2)``.
    """
    if profile not in NOISE_DENSITY:
        raise ValueError(
            f"imu noise profile {profile!r}: expected one of {', '.join(NOISE_DENSITY)}"
        )
    if not rate_hz > 0:
        raise ValueError(f"imu rate {rate_hz!r} Hz: expected > 0")
    acc, gyro = NOISE_DENSITY[profile]
    bw = math.sqrt(rate_hz / 2.0)
    return acc * bw, gyro * bw


def _cols(x: ArrayLike, name: str) -> FloatArray:
    arr = np.atleast_2d(np.asarray(x, dtype=float))
    if arr.shape[-1] != 3:
        raise ValueError(f"imu {name}: shape {arr.shape}: expected (..., 3)")
    return arr


def truth(
    pose: ArrayLike,
    rates: ArrayLike,
    accels: ArrayLike,
    r: ArrayLike = (0.0, 0.0, 0.0),
    g: float = G,
) -> FloatArray:
    """Noise-free IMU channels from the body motion.

    Parameters
    ----------
    pose : array, shape (N, 3) or (3,)
        ``[zs, theta, phi]``: heave (m), pitch, roll (rad). Only the angles matter here.
    rates : array, shape (N, 3) or (3,)
        ``[zs', theta', phi']`` (m/s, rad/s).
    accels : array, shape (N, 3) or (3,)
        ``[zs'', theta'', phi'']`` (m/s^2, rad/s^2).
    r : 3 floats
        IMU position from the CG in the body frame ``(ex, ey, ez)``, m.
    g : float
        Gravity, m/s^2 (0 gives the motion alone).

    Returns
    -------
    ndarray, shape (N, 6)
        ``[ax, ay, az, p, q, r]`` (m/s^2, rad/s).
    """
    P, V, A = _cols(pose, "pose"), _cols(rates, "rates"), _cols(accels, "accels")
    th, ph = P[:, 1], P[:, 2]
    thd, phd = V[:, 1], V[:, 2]
    zdd, thdd, phdd = A[:, 0], A[:, 1], A[:, 2]
    cth, sth, cph, sph = np.cos(th), np.sin(th), np.cos(ph), np.sin(ph)
    omega = np.stack([phd, thd * cph, -thd * sph], axis=1)
    alpha = np.stack(
        [phdd, thdd * cph - thd * phd * sph, -thdd * sph - thd * phd * cph], axis=1
    )
    fz = zdd + g
    f_cg = np.stack([-sth * fz, sph * cth * fz, cph * cth * fz], axis=1)
    rv = np.broadcast_to(np.asarray(r, dtype=float), omega.shape)
    f = f_cg + _cross(alpha, rv) + _cross(omega, _cross(omega, rv))
    return np.concatenate([f, omega], axis=1)


def truth_sample(pose: Sequence[float] | FloatArray, rates: Sequence[float] | FloatArray,
                 accels: Sequence[float] | FloatArray, r: Sequence[float] = (0.0, 0.0, 0.0),
                 g: float = G) -> list[float]:
    """One sample of :func:`truth` in plain floats, for the plant's real-time tick.

    The same equations as :func:`truth` (a test checks they agree); numpy's per-call overhead
    would be most of a tick here.
    """
    th, ph = pose[1], pose[2]
    thd, phd = rates[1], rates[2]
    zdd, thdd, phdd = accels[0], accels[1], accels[2]
    cth, sth, cph, sph = math.cos(th), math.sin(th), math.cos(ph), math.sin(ph)
    w = (phd, thd * cph, -thd * sph)
    al = (phdd, thdd * cph - thd * phd * sph, -thdd * sph - thd * phd * cph)
    fz = zdd + g
    rx, ry, rz = r[0], r[1], r[2]
    # alpha x r, omega x r, omega x (omega x r)
    ax_, ay_, az_ = al[1] * rz - al[2] * ry, al[2] * rx - al[0] * rz, al[0] * ry - al[1] * rx
    wx, wy, wz = w[1] * rz - w[2] * ry, w[2] * rx - w[0] * rz, w[0] * ry - w[1] * rx
    cx, cy, cz = w[1] * wz - w[2] * wy, w[2] * wx - w[0] * wz, w[0] * wy - w[1] * wx
    return [-sth * fz + ax_ + cx, sph * cth * fz + ay_ + cy, cph * cth * fz + az_ + cz,
            w[0], w[1], w[2]]


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of (N, 3) arrays (np.cross costs ~40 us a call on one row)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


class Imu:
    """A noisy, biased IMU at a fixed mount.

    Parameters
    ----------
    r : 3 floats
        Mount ``(ex, ey, ez)`` from the CG, m.
    rate_hz : float
        Sample rate, Hz (sets the per-sample noise).
    noise : str
        ``"realistic"``, ``"paper"`` or ``"none"``.
    bias : 6 floats
        Constant bias ``[ax, ay, az]`` m/s^2, ``[p, q, r]`` rad/s.
    seed : int
        Seed of the noise generator (``numpy.random.default_rng``).
    """

    def __init__(
        self,
        r: Sequence[float],
        rate_hz: float = 500.0,
        noise: str = "realistic",
        bias: Sequence[float] = (0.0,) * 6,
        seed: int = 0,
    ) -> None:
        self.r = tuple(float(v) for v in r)
        if len(self.r) != 3:
            raise ValueError(f"imu position {r!r}: expected 3 values (ex, ey, ez)")
        self.bias = np.asarray(bias, dtype=float)
        if self.bias.shape != (6,):
            raise ValueError(f"imu bias {bias!r}: expected 6 values")
        self.noise = noise
        sa, sg = noise_sigma(noise, rate_hz)
        self.sigma = np.array([sa, sa, sa, sg, sg, sg])
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Restart the noise sequence from the seed."""
        self.rng = np.random.default_rng(self.seed)

    def truth(self, pose: ArrayLike, rates: ArrayLike, accels: ArrayLike) -> FloatArray:
        """Noise- and bias-free channels at this mount, shape (N, 6); see :func:`truth`."""
        return truth(pose, rates, accels, self.r)

    def measure(self, pose: ArrayLike, rates: ArrayLike, accels: ArrayLike) -> FloatArray:
        """Truth + bias + white noise, shape (N, 6)."""
        y = self.truth(pose, rates, accels)
        return y + self.bias + self.sigma * self.rng.standard_normal(y.shape)
