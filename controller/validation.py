"""Validation of an identified model against fresh data: the NRMSE fit percentage.

``fit = 100 * (1 - ||y - y_hat|| / ||y - mean(y)||)`` per output, as MATLAB's ``compare`` reports
it (100 is perfect, 0 is no better than the mean, negative is worse). The simulation is
scipy.signal.dlsim on the aligned timeline (``y[k] = C x[k] + D u[k]``, feedthrough included).
"""

from __future__ import annotations

import numpy as np
import scipy  # scipy.signal loads at its first use (~0.7 s): a node's loop needs none of it
from numpy.typing import NDArray

from fullcar import StateSpace

FloatArray = NDArray[np.float64]


def nrmse_fit(y: FloatArray, y_hat: FloatArray) -> FloatArray:
    """NRMSE fit per output, percent.

    Parameters
    ----------
    y : ndarray, shape (N, p)
        Measured (or true) outputs.
    y_hat : ndarray, shape (N, p)
        Model outputs, same units.

    Returns
    -------
    ndarray, shape (p,)
        ``100 * (1 - ||y - y_hat|| / ||y - mean(y)||)`` per column.
    """
    a = np.asarray(y, dtype=float)
    b = np.asarray(y_hat, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if b.ndim == 1:
        b = b[:, None]
    if a.shape != b.shape or a.ndim != 2 or a.shape[0] < 2:
        raise ValueError(f"y {a.shape} and y_hat {b.shape}: expected equal shapes (N, p), N >= 2")
    den = np.linalg.norm(a - a.mean(axis=0), axis=0)
    if np.any(den == 0):
        raise ValueError("y: a constant output column has no defined NRMSE fit")
    return np.asarray(100.0 * (1.0 - np.linalg.norm(a - b, axis=0) / den))


def simulate(ss: StateSpace, u: FloatArray, x0: FloatArray | None = None) -> FloatArray:
    """Discrete response ``y[k] = C x[k] + D u[k]``, ``x[k+1] = A x[k] + B u[k]``.

    Parameters
    ----------
    ss : fullcar.StateSpace
        Discrete model (``dt > 0``).
    u : ndarray, shape (N, m)
        Inputs per tick.
    x0 : ndarray, shape (n,), optional
        Initial state (default zero).

    Returns
    -------
    ndarray, shape (N, p)
    """
    if not ss.dt > 0:
        raise ValueError(f"model dt={ss.dt!r}: expected a discrete model (dt > 0)")
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != ss.B.shape[1]:
        raise ValueError(f"u of shape {u.shape}: expected (N, {ss.B.shape[1]})")
    _, y, _ = scipy.signal.dlsim((ss.A, ss.B, ss.C, ss.D, ss.dt), u, x0=x0)
    return np.asarray(y).reshape(u.shape[0], -1)


def validate(ss: StateSpace, u: FloatArray, y: FloatArray) -> FloatArray:
    """NRMSE fit (percent, shape (p,)) of ``ss`` driven by ``u`` against measured ``y``."""
    return nrmse_fit(y, simulate(ss, u))
