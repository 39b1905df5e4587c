"""Steady-state Kalman filter for the design model, in the bench's one-sample-delay timeline.

Model (discrete, sample time dt)::

    x[k+1] = A x[k] + Bf F[k] + Bw w[k]      w = road vertical velocities, white, cov Qw
    y[k]   = C x[k] + Df F[k] + v[k]         v = IMU noise, white, cov R (from the calibration)

The road input is not measured: it is treated as process noise of intensity ``Qw`` (a white
road velocity per corner; see :func:`road_velocity_variance` for the value an ISO 8608 road
implies). The gain comes from python-control's ``dlqe``, which returns the *predictor* gain
``L = A P C^T (C P C^T + R)^-1`` with ``P`` the a-priori (one-step-predicted) covariance. The
*filter* (current-estimator) gain used here is ``M = P C^T (C P C^T + R)^-1`` (so ``L = A M``).

Timeline (docs/CONTRACTS.md): sample ``y_k`` already felt ``F_k`` (known: it was commanded).
:meth:`SteadyStateKalman.update` gives ``x_k|k``, :meth:`predict` gives ``x_k+1|k`` with the same
``F_k``; the command for tick ``k+1`` is computed from ``x_k+1|k``. No stale estimate is ever used.

Written by hand: only the two-line update/predict; the Riccati solution is python-control's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SteadyStateKalman:
    """A steady-state Kalman filter.

    Attributes
    ----------
    A, Bf, C, Df : ndarray
        Model, shapes (n, n), (n, m), (p, n), (p, m).
    M : ndarray, shape (n, p)
        Filter gain: ``x_k|k = x_k|k-1 + M (y_k - C x_k|k-1 - Df F_k)``.
    L : ndarray, shape (n, p)
        Predictor gain ``A M`` (what ``control.dlqe`` returns).
    P : ndarray, shape (n, n)
        A-priori steady-state error covariance.
    """

    A: FloatArray
    Bf: FloatArray
    C: FloatArray
    Df: FloatArray
    M: FloatArray
    L: FloatArray
    P: FloatArray

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def update(self, x_prior: FloatArray, y: FloatArray, F: FloatArray) -> FloatArray:
        """Measurement update: ``x_k|k`` from ``x_k|k-1``, sample ``y_k`` (p,) and force ``F_k``."""
        innovation = y - self.C @ x_prior - self.Df @ F
        return x_prior + self.M @ innovation

    def predict(self, x_post: FloatArray, F: FloatArray) -> FloatArray:
        """Time update: ``x_k+1|k = A x_k|k + Bf F_k``."""
        return self.A @ x_post + self.Bf @ F

    def output(self, x: FloatArray, F: FloatArray) -> FloatArray:
        """The model's noise-free output ``C x + Df F`` (p,)."""
        return self.C @ x + self.Df @ F

    def error_poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of the estimation error dynamics ``A - L C``."""
        return np.asarray(np.linalg.eigvals(self.A - self.L @ self.C), dtype=complex)


def design_kalman(
    A: FloatArray,
    Bf: FloatArray,
    Bw: FloatArray,
    C: FloatArray,
    Df: FloatArray,
    Qw: FloatArray,
    R: FloatArray,
    state_noise: float = 0.0,
) -> SteadyStateKalman:
    """Steady-state Kalman filter gains.

    Parameters
    ----------
    A, Bf, Bw, C, Df : ndarray
        Discrete model; ``Bw`` (n, q) is how the process noise (road velocity) enters.
    Qw : ndarray, shape (q, q)
        Process-noise covariance per sample, (m/s)^2 for road velocities.
    R : ndarray, shape (p, p) or (p,)
        Measurement-noise covariance per sample (or its diagonal).
    state_noise : float
        Extra white noise variance on every state, relative to ``max(diag(Bw Qw Bw^T))``
        (robustness to model error; 0 for none).

    Returns
    -------
    SteadyStateKalman
    """
    import control  # here, not at the top: it imports matplotlib.pyplot (~1 s at a node's start)

    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    C = np.asarray(C, dtype=float)
    Rm = np.asarray(R, dtype=float)
    if Rm.ndim == 1:
        Rm = np.diag(Rm)
    if Rm.shape != (C.shape[0], C.shape[0]) or np.any(np.diag(Rm) <= 0):
        raise ValueError(f"measurement covariance R of shape {Rm.shape} with diagonal "
                         f"{np.diag(Rm)}: expected ({C.shape[0]}, {C.shape[0]}), positive")
    Bw = np.asarray(Bw, dtype=float)
    Qw = np.atleast_2d(np.asarray(Qw, dtype=float))
    G = np.hstack([Bw, np.eye(n)])
    Qx = state_noise * float(np.max(np.diag(Bw @ Qw @ Bw.T)))
    QN = np.zeros((G.shape[1], G.shape[1]))
    QN[: Bw.shape[1], : Bw.shape[1]] = Qw
    QN[Bw.shape[1]:, Bw.shape[1]:] = Qx * np.eye(n)
    L_pred, P, _ = control.dlqe(A, G, C, QN, Rm)
    P = np.asarray(P, dtype=float)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rm)
    return SteadyStateKalman(
        A=A, Bf=np.asarray(Bf, dtype=float), C=C, Df=np.asarray(Df, dtype=float),
        M=M, L=np.asarray(L_pred, dtype=float), P=P,
    )


def road_velocity_variance(gd_n0: float, speed_mps: float, rate_hz: float,
                           n0: float = 0.1) -> float:
    """Per-sample variance of the road vertical velocity of an ISO 8608 road, (m/s)^2.

    ``Gd(n) = Gd(n0) (n/n0)^-2`` gives a flat slope spectrum ``(2 pi n0)^2 Gd(n0)`` (1/(cycle/m));
    the vertical velocity at speed ``V`` has the flat one-sided PSD ``V (2 pi n0)^2 Gd(n0)``
    (m^2/s^2/Hz); sampled at ``rate_hz`` its variance is that times ``rate_hz / 2``.
    """
    return speed_mps * (2.0 * np.pi * n0) ** 2 * gd_n0 * rate_hz / 2.0
