"""The design road and the design-model closed loop that checks each LQG (peak_mu).

:func:`bumpy_road` (the paper's eq. (29), ZOH velocities), :func:`simulate_design` (an LQG on
its own noise-free design model) and :func:`blackbox_deflection_estimate` (the deflection a
black-box route can infer from its IMU outputs and the road). Re-exported by
:mod:`controller.design`. Written by hand (a loop and two integrals); filters are scipy's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy  # scipy.signal loads at its first use (~0.7 s): a node's loop needs none of it
from numpy.typing import NDArray

from fullcar import FullCarParams

if TYPE_CHECKING:
    from controller.design import DesignModel, Lqg

FloatArray = NDArray[np.float64]
#: High-pass corner of the black-box deflection estimate, Hz.
BLACKBOX_DEFLECTION_HIGHPASS_HZ = 0.2


def bumpy_road(rate_hz: float, wheelbase: float, speed: float = 20.0, duration: float = 5.0,
               height: float = 0.1, wavelength: float = 20.0,
               right_lag_m: float = 1.0) -> FloatArray:
    """The paper's bumpy road (eq. (29)) as ZOH road velocities, m/s, shape (n, 4).

    Two cosine bumps of ``height`` over ``2 wavelength``; FR and RR meet it ``right_lag_m`` after
    FL and RL, the rear ``wheelbase`` after the front. Velocity ``(z[k+1] - z[k]) dt^-1``.
    """
    dt = 1.0 / rate_hz
    n = round(duration * rate_hz)
    t = np.arange(n + 1) * dt
    delays = np.array([0.0, right_lag_m, wheelbase, wheelbase + right_lag_m]) / speed
    omega = 2.0 * np.pi * speed / wavelength
    z = np.zeros((n + 1, 4))
    for i, d in enumerate(delays):
        s = t - d
        on = (s >= 0) & (s <= 2.0 * wavelength / speed)
        z[on, i] = 0.5 * height * (1.0 - np.cos(omega * s[on]))
    return np.diff(z, axis=0) / dt


def simulate_design(model: DesignModel, lqg: Lqg, q: FloatArray) -> dict[str, FloatArray]:
    """Closed loop of ``lqg`` on ``model`` over road velocities ``q`` (n, 4), noise-free.

    Returns ``{"z": (n, r) performance outputs, "y": (n, 3) IMU outputs, "F": (n, 4)
    forces}``.
    """
    n = q.shape[0]
    x = np.zeros(model.n_states)
    F = np.zeros(4)
    lqg.reset()
    zs = np.empty((n, model.Cz.shape[0]))
    ys = np.empty((n, 3))
    Fs = np.empty((n, 4))
    for k in range(n):
        y = model.C @ x + model.Dq @ q[k] + model.Df @ F
        ys[k] = y
        zs[k] = model.Cz @ x + model.Dz @ F
        Fs[k] = F
        F_next = lqg.on_measurement(y, F)
        x = model.A @ x + model.Bq @ q[k] + model.Bf @ F
        F = F_next
    lqg.reset()
    return {"z": zs, "y": ys, "F": Fs}


def blackbox_deflection_estimate(y: FloatArray, q: FloatArray, dt: float,
                                 nominal: FullCarParams, rates: bool = True) -> FloatArray:
    """Relative suspension deflections estimated from IMU outputs and the road, (n, 4).

    The black-box model has no deflection output, but its IMU outputs and the (known) design
    road give one: integrate the pitch and roll rates to angles and the CG heave acceleration
    ``az + ex theta'' - ey phi''`` twice to heave (forward Euler, from rest), map them to the
    body corners with the nominal geometry (:func:`fullcar.model.corner_matrix`), and subtract
    the road height (the integral of ``q``): ``mu_i ~ (z_body,i - z_road,i) / zmax``. This
    neglects the tyre deflection (a few mm against a rattle space of ~0.1 m) and uses the
    user's nominal geometry (a, b, track, IMU position), not the truth. The double integral
    of an identified model's acceleration drifts (its gain below the campaign's band is not
    reliable), so the estimate is high-passed (zero phase, 2nd-order Butterworth at
    :data:`BLACKBOX_DEFLECTION_HIGHPASS_HZ`); the bumpy road's deflection is at ~1 Hz.

    Parameters
    ----------
    y : ndarray, shape (n, 3)
        ``[az (m/s^2), pitch rate, roll rate (rad/s)]`` (or the angular accelerations with
        ``rates=False``).
    q : ndarray, shape (n, 4)
        Road velocities, m/s.
    dt : float
        Sample time, s.
    nominal : FullCarParams
        Geometry and ``zmax``.
    """
    from fullcar.model import corner_matrix

    if rates:
        th_d, ph_d = y[:, 1], y[:, 2]
        th_dd, ph_dd = np.gradient(th_d, dt), np.gradient(ph_d, dt)
    else:
        th_dd, ph_dd = y[:, 1], y[:, 2]
        th_d, ph_d = np.cumsum(th_dd) * dt, np.cumsum(ph_dd) * dt
    zs_dd = y[:, 0] + nominal.ex * th_dd - nominal.ey * ph_dd
    zs_d = np.concatenate([[0.0], np.cumsum(zs_dd[:-1]) * dt])
    zs = np.concatenate([[0.0], np.cumsum(zs_d[:-1]) * dt])
    th = np.concatenate([[0.0], np.cumsum(th_d[:-1]) * dt])
    ph = np.concatenate([[0.0], np.cumsum(ph_d[:-1]) * dt])
    body = np.column_stack([zs, th, ph]) @ corner_matrix(nominal).T
    road = np.vstack([np.zeros((1, 4)), np.cumsum(q[:-1], axis=0) * dt])
    b, a = scipy.signal.butter(2, BLACKBOX_DEFLECTION_HIGHPASS_HZ * 2.0 * dt, btype="high")
    return np.asarray(scipy.signal.filtfilt(b, a, (body - road) / nominal.zmax, axis=0),
                      dtype=float)
