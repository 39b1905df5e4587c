"""The linear 7-DOF full-car model, derived from Newton's equations (1)-(3) of Attia et al. 2018.

Not from the paper's appendix, whose matrices are garbled (see ``docs/model.md``).

Coordinates: x forward, y left, z up (right-handed); pitch ``theta`` about +y, roll ``phi``
about +x. A body point at (X, Y) from the CG moves vertically by ``zs + Y*phi - X*theta``
(eq. (3): ``+w*phi`` at the left wheels, ``-a*theta`` at the front). Corners are ordered
FL, FR, RL, RR at (a, w), (a, -w), (-b, w), (-b, -w).

Equations, with corner matrix ``T`` (4x3, rows ``[1, -X_i, Y_i]``) and body velocity
``v = [zs', theta', phi']``::

    F_i   = -k_i x_i - c_i (T_i v - zw_i') + u_i          suspension force on the body (2)
    M v'  = T^T F,  M = diag(ms, Iy, Ix)                   body (1)
    m_i zw_i'' = -F_i - kt x_{4+i}                         wheels (1)
    x_i'  = T_i v - zw_i'                                  suspension deflection rate
    x_{4+i}' = zw_i' - q_i                                 tyre deflection rate

State order (the paper's): ``x1..x4`` suspension deflections FL FR RL RR (m), ``x5..x8`` tyre
deflections (m), ``x9..x11`` heave, pitch and roll rates (m/s, rad/s), ``x12..x15`` wheel
vertical velocities (m/s). Inputs ``u = [q1..q4, F1..F4]``: road vertical velocities (m/s) and
actuator forces (N, positive pushing body and wheel apart).

The model has one eigenvalue exactly 0: ``d/dt(x1-x2-x3+x4+x5-x6-x7+x8) = -(q1-q2-q3+q4)``, the
road's warp integrated. That mode is uncontrollable from F and unobservable from the body motion;
:func:`warp_free` gives the 14-state model without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from fullcar.params import FullCarParams

FloatArray = NDArray[np.float64]

N_STATES = 15
N_INPUTS = 8
STATE_NAMES = (
    "defl_fl", "defl_fr", "defl_rl", "defl_rr",
    "tyre_fl", "tyre_fr", "tyre_rl", "tyre_rr",
    "zs_dot", "theta_dot", "phi_dot",
    "zw_fl_dot", "zw_fr_dot", "zw_rl_dot", "zw_rr_dot",
)  # fmt: skip
INPUT_NAMES = ("q_fl", "q_fr", "q_rl", "q_rr", "F_fl", "F_fr", "F_rl", "F_rr")
#: Left eigenvector of the zero eigenvalue: the corner warp combination of the deflections.
WARP_ROW = np.array([1, -1, -1, 1, 1, -1, -1, 1, 0, 0, 0, 0, 0, 0, 0], dtype=float)


@dataclass(frozen=True)
class StateSpace:
    """A linear model ``x' = A x + B u, y = C x + D u`` (continuous) or ``x+ = ...`` (discrete).

    Attributes
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    C : ndarray, shape (p, n)
    D : ndarray, shape (p, m)
    dt : float
        Sample time, s; 0 for continuous time.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    dt: float = 0.0

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def frf(self, freqs_hz: FloatArray) -> NDArray[np.complex128]:
        """Frequency response at ``freqs_hz``, shape (nf, p, m).

        Continuous: ``C (j w I - A)^-1 B + D``; discrete: at ``z = exp(j w dt)``.
        """
        f = np.asarray(freqs_hz, dtype=float)
        s = np.exp(2j * np.pi * f * self.dt) if self.dt > 0 else 2j * np.pi * f
        n = self.A.shape[0]
        out = np.empty((f.size, self.C.shape[0], self.B.shape[1]), dtype=complex)
        eye = np.eye(n)
        for k, sk in enumerate(s):
            out[k] = self.C @ np.linalg.solve(sk * eye - self.A, self.B) + self.D
        return out


def corner_matrix(p: FullCarParams) -> FloatArray:
    """Map body velocities ``[zs', theta', phi']`` to corner vertical velocities, shape (4, 3).

    Rows ``[1, -X_i, Y_i]`` with the left wheels at ``Y = w_left`` and the right at
    ``Y = -w_right`` (both ``w`` for the symmetric car, ``cg_y = 0``).
    """
    wl, wr = p.w_left, p.w_right
    return np.array(
        [[1.0, -p.a, wl], [1.0, -p.a, -wr], [1.0, p.b, wl], [1.0, p.b, -wr]], dtype=float
    )


def _corner_values(front: float, rear: float) -> FloatArray:
    return np.array([front, front, rear, rear], dtype=float)


def continuous_model(p: FullCarParams) -> tuple[FloatArray, FloatArray]:
    """The state equation ``x' = A x + B u``.

    Returns
    -------
    A : ndarray, shape (15, 15)
    B : ndarray, shape (15, 8)
        Columns: road velocities q1..q4 (m/s), then forces F1..F4 (N).
    """
    T = corner_matrix(p)
    k = _corner_values(p.kf, p.kr)
    c = _corner_values(p.cf, p.cr)
    mw = _corner_values(p.mf, p.mr)
    Minv = np.diag([1.0 / p.ms, 1.0 / p.Iy, 1.0 / p.Ix])
    # Suspension force F = Fx x + Fu u, as rows over the 15 states and 8 inputs.
    Fx = np.zeros((4, N_STATES))
    Fx[:, 0:4] = -np.diag(k)
    Fx[:, 8:11] = -c[:, None] * T
    Fx[:, 11:15] = np.diag(c)
    Fu = np.zeros((4, N_INPUTS))
    Fu[:, 4:8] = np.eye(4)

    A = np.zeros((N_STATES, N_STATES))
    B = np.zeros((N_STATES, N_INPUTS))
    A[0:4, 8:11] = T
    A[0:4, 11:15] = -np.eye(4)
    A[4:8, 11:15] = np.eye(4)
    B[4:8, 0:4] = -np.eye(4)
    A[8:11] = Minv @ T.T @ Fx
    B[8:11] = Minv @ T.T @ Fu
    Kt = np.zeros((4, N_STATES))
    Kt[:, 4:8] = p.kt * np.eye(4)
    A[11:15] = (-Fx - Kt) / mw[:, None]
    B[11:15] = -Fu / mw[:, None]
    return A, B


def body_acceleration_output(p: FullCarParams) -> tuple[FloatArray, FloatArray]:
    """Body accelerations at the CG ``[zs'', theta'', phi'']``: ``y = C x + D u``, (3,15), (3,8)."""
    A, B = continuous_model(p)
    return A[8:11].copy(), B[8:11].copy()


def imu_output(p: FullCarParams, rates: bool = True) -> tuple[FloatArray, FloatArray]:
    """The linearised IMU channels the controller uses, at the IMU position ``(ex, ey, ez)``.

    Parameters
    ----------
    p : FullCarParams
    rates : bool
        True: ``[az, theta', phi']`` (vertical acceleration, m/s^2, gravity removed; pitch
        and roll rates as the gyro measures them, rad/s). False: ``[az, theta'', phi'']``, the
        paper's angular accelerations.

    Returns
    -------
    C : ndarray, shape (3, 15)
    D : ndarray, shape (3, 8)

    Notes
    -----
    To first order the vertical acceleration of the body point ``r = (ex, ey, ez)`` is
    ``zs'' - ex theta'' + ey phi''`` (``alpha x r``; the centripetal terms are second order and
    ``ez`` only enters the horizontal channels).
    """
    Cb, Db = body_acceleration_output(p)
    lever = np.array([1.0, -p.ex, p.ey])
    C = np.zeros((3, N_STATES))
    D = np.zeros((3, N_INPUTS))
    C[0] = lever @ Cb
    D[0] = lever @ Db
    if rates:
        C[1, 9] = 1.0
        C[2, 10] = 1.0
    else:
        C[1:] = Cb[1:]
        D[1:] = Db[1:]
    return C, D


def warp_free(A: FloatArray, B: FloatArray, p: FullCarParams) -> tuple[FloatArray, FloatArray,
                                                                        FloatArray]:
    """Remove the static warp mode: the 14-state model in coordinates ``z = V^T x``.

    The warp mode's right eigenvector ``r`` (``A r = 0``) is a static corner-load pattern
    ``F = s (1, -1, -1, 1)`` that the body does not feel. With ``V`` an orthonormal basis of
    ``r``'s orthogonal complement, ``x = V z + r xi`` and ``z' = V^T A V z + V^T B u`` exactly.

    Returns
    -------
    Az : ndarray, shape (14, 14)
    Bz : ndarray, shape (14, m)
    V : ndarray, shape (15, 14)
        ``x ~ V z`` (up to the unobservable static warp).
    """
    r = warp_right_vector(p)
    V = scipy.linalg.null_space(r[None, :])
    return V.T @ A @ V, V.T @ B, V


def warp_right_vector(p: FullCarParams) -> FloatArray:
    """Unit right eigenvector of the zero eigenvalue, shape (15,)."""
    sign = np.array([1.0, -1.0, -1.0, 1.0])
    k = _corner_values(p.kf, p.kr)
    r = np.zeros(N_STATES)
    r[0:4] = -sign / k
    r[4:8] = -sign / p.kt
    return r / np.linalg.norm(r)


def discretize_zoh(A: FloatArray, B: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order-hold discretisation: ``Ad = e^{A dt}``, ``Bd = int_0^dt e^{A s} ds B``.

    Exact for inputs held constant over each sample (the plant's forces and road velocities are).
    """
    if not dt > 0:
        raise ValueError(f"sample time dt={dt!r}: expected a value > 0 s")
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def linear_imu_model(p: FullCarParams, dt: float = 0.0, rates: bool = True) -> StateSpace:
    """The full 15-state model from ``[q, F]`` to the IMU channels, continuous or ZOH-discrete."""
    A, B = continuous_model(p)
    C, D = imu_output(p, rates=rates)
    if dt > 0:
        A, B = discretize_zoh(A, B, dt)
    return StateSpace(A, B, C, D, dt)
