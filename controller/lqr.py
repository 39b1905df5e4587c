"""Discrete LQR on a performance output, with the cross term the force feed-through needs.

The cost is a weighted sum of squared performance outputs ``z_k = Cz x_k + Dz F_k`` (body
accelerations feel the forces directly, so ``Dz != 0``) plus a force penalty::

    J = sum_k  z_k^T W z_k + F_k^T Rf F_k
      = sum_k  x^T (Cz^T W Cz) x + 2 x^T (Cz^T W Dz) F + F^T (Dz^T W Dz + Rf) F

so ``Q = Cz^T W Cz``, ``N = Cz^T W Dz``, ``R = Dz^T W Dz + Rf``, solved by python-control's
``dlqr`` (slycot; scipy's solver if slycot reports an inaccurate solution). Pose it on a
model without uncontrollable marginal modes (the 14-state warp-free
full car, or an identified minimal model): on all 15 physical states there is no stabilising
solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LqrGain:
    """State feedback ``F = -K x``.

    Attributes
    ----------
    K : ndarray, shape (m, n)
    S : ndarray, shape (n, n)
        Riccati solution.
    poles : ndarray, shape (n,)
        Closed-loop eigenvalues of ``A - B K`` (discrete).
    """

    K: FloatArray
    S: FloatArray
    poles: NDArray[np.complex128]

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.poles)))


def output_cost(Cz: FloatArray, Dz: FloatArray, W: FloatArray,
                Rf: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Quadratic weights ``(Q, R, N)`` of an output cost.

    Parameters
    ----------
    Cz : ndarray, shape (r, n)
    Dz : ndarray, shape (r, m)
    W : ndarray, shape (r,) or (r, r)
        Output weights (a vector means a diagonal).
    Rf : ndarray, shape (m,) or (m, m)
        Direct force weights.
    """
    Wm = np.diag(W) if np.ndim(W) == 1 else np.asarray(W, dtype=float)
    Rm = np.diag(Rf) if np.ndim(Rf) == 1 else np.asarray(Rf, dtype=float)
    if Wm.shape != (Cz.shape[0], Cz.shape[0]):
        raise ValueError(f"output weight W of shape {Wm.shape}: expected {(Cz.shape[0],) * 2}")
    Q = Cz.T @ Wm @ Cz
    N = Cz.T @ Wm @ Dz
    R = Dz.T @ Wm @ Dz + Rm
    return 0.5 * (Q + Q.T), 0.5 * (R + R.T), N


def dlqr_gain(A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray,
              N: FloatArray | None = None) -> LqrGain:
    """Discrete LQR gain by python-control's ``dlqr`` (with the cross term ``N``).

    Raises
    ------
    ValueError
        If the Riccati equation has no stabilising solution.
    """
    import control  # here, not at the top: it imports matplotlib.pyplot (~1 s at a node's start)

    Nm = np.zeros((A.shape[0], B.shape[1])) if N is None else N
    try:
        K, S, _ = control.dlqr(A, B, Q, R, Nm)
    except Exception:  # slycot warns (as an error) on poorly scaled or near-marginal problems
        try:
            K, S, _ = control.dlqr(A, B, Q, R, Nm, method="scipy")
        except Exception as exc:  # slycot / scipy raise various types
            raise ValueError(f"LQR design failed ({exc}): is the model stabilisable "
                             "(warp-free coordinates)?") from exc
    K = np.asarray(K, dtype=float)
    poles = np.linalg.eigvals(A - B @ K)
    if np.max(np.abs(poles)) >= 1.0:
        raise ValueError(f"LQR closed loop unstable (spectral radius {np.max(np.abs(poles)):.4f})")
    return LqrGain(K=K, S=np.asarray(S, dtype=float), poles=poles)
