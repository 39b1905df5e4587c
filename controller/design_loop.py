"""The linear closed loop of an LQG on its car and its rows on the design roads.

:func:`closed_loop` builds the loop of any :class:`controller.design.Lqg` on a model from the
LQG's one-tick product; :func:`noise_variance` (discrete Lyapunov) gives the IMU noise's share
of the 7 rows (heave at the IMU, pitch, roll, tyre loads 1-4), :func:`iso_variance` the rows on
the ISO 8608 class C design road (frequency response), :func:`simulate_loop` the bumpy design
road with the force limit, :func:`roughness_levels` the road-adaptive detector's levels. Used by
the weight search (:mod:`controller.minimax`). Written by hand: the block algebra and the
design road's spectrum; the Lyapunov solution and the filters are scipy's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy  # scipy.signal loads at its first use (~0.7 s): a node's loop needs none of it
import scipy.linalg
from numpy.typing import NDArray

from controller.design_road import bumpy_road
from fullcar.iso8608 import ISO_BAND, N0, iso_gd_n0

if TYPE_CHECKING:
    from controller.design import DesignModel, Lqg

FloatArray = NDArray[np.float64]

#: ISO 8608 design road: speed (m/s) and the class C Gd(n0) (m^3).
ISO_SPEED, ISO_GD_N0 = 10.0, iso_gd_n0("C")


@dataclass(frozen=True)
class ClosedLoop:
    """The linear closed loop of an LQG on its model, states ``[x_k; x_k|k-1; F_k]``.

    ``xc+ = A xc + Bq q + Bv v``; the 7 rows ``r = Cr xc + Dr q`` (heave at the IMU, pitch and
    roll accelerations, tyre loads 1-4); ``v`` the IMU noise (3,).
    """

    A: FloatArray
    Bq: FloatArray
    Bv: FloatArray
    Cr: FloatArray
    Dr: FloatArray


def row_matrices(model: DesignModel) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(Cx, Df, Dq)`` of the 7 rows in the model's states, force and road, (7, n) (7, 4)
    (7, 4): heave is the IMU's vertical acceleration, pitch and roll the body's, then eta."""
    eta = model.index("eta")
    Cx = np.vstack([model.C[:1], model.Cz[1:3], model.Cz[eta]])
    Df = np.vstack([model.Df[:1], model.Dz[1:3], model.Dz[eta]])
    Dq = np.zeros((7, 4))
    Dq[0] = model.Dq[0]
    return Cx, Df, Dq


def closed_loop(model: DesignModel, lqg: Lqg) -> ClosedLoop:
    """The loop of :class:`controller.design.Lqg` on ``model``, linear (no saturation).

    Built from the LQG's one-tick product ``[x_k|k; x_k+1|k; F_k+1] = W [x_k|k-1; y_k; F_k]``
    (any observer and any force feedback it holds), with ``y_k = C x_k + Dq q_k + Df F_k + v_k``.
    """
    W = lqg.step_matrix
    n, m, p = model.n_states, lqg.kf.n_states, model.C.shape[0]
    Wx, Wy, Wf = W[m:, :m], W[m:, m:m + p], W[m:, m + p:]  # rows: prior, then the force
    N = n + m + 4
    A = np.zeros((N, N))
    A[:n, :n], A[:n, n + m:] = model.A, model.Bf
    A[n:, :n] = Wy @ model.C
    A[n:, n:n + m] = Wx
    A[n:, n + m:] = Wf + Wy @ model.Df
    Bq = np.vstack([model.Bq, Wy @ model.Dq])
    Bv = np.vstack([np.zeros((n, p)), Wy])
    Cx, Df, Dq = row_matrices(model)
    Cr = np.hstack([Cx, np.zeros((7, m)), Df])
    return ClosedLoop(A, Bq, Bv, Cr, Dq)


def noise_variance(loop: ClosedLoop, noise_var: FloatArray) -> FloatArray:
    """Stationary variance of the 7 rows driven by IMU noise of variance ``noise_var`` (3,)."""
    P = scipy.linalg.solve_discrete_lyapunov(loop.A, loop.Bv @ np.diag(noise_var) @ loop.Bv.T)
    return np.einsum("ij,jk,ik->i", loop.Cr, P, loop.Cr)


def force_step_variance(road: ClosedLoop, noise: ClosedLoop, noise_var: FloatArray, dt: float,
                        wheelbase: float, speed: float = ISO_SPEED) -> FloatArray:
    """Variance of each actuator's force change per tick, N^2 (4,): on the ISO C design road
    (at ``speed``, m/s) through ``road`` plus the IMU noise through ``noise`` (both loops end
    with the force)."""
    out = np.zeros(4)
    for loop, driven_by_road in ((road, True), (noise, False)):
        f0 = loop.A.shape[0] - 4
        C = loop.A[f0:].copy()
        C[:, f0:] -= np.eye(4)  # F_k+1 - F_k
        if driven_by_road:
            out += iso_variance(loop.A, loop.Bq, C, loop.Bq[f0:], dt, wheelbase, speed=speed)
        else:
            R = np.diag(noise_var)
            P = scipy.linalg.solve_discrete_lyapunov(loop.A, loop.Bv @ R @ loop.Bv.T)
            Dv = loop.Bv[f0:]
            out += np.einsum("ij,jk,ik->i", C, P, C) + np.einsum("ij,jk,ik->i", Dv, R, Dv)
    return out


def iso_frequencies(n_freq: int = 240, speed: float = ISO_SPEED) -> FloatArray:
    """The ISO design road's frequency grid, Hz (log-spaced over the ISO band at ``speed``,
    m/s)."""
    return np.geomspace(ISO_BAND[0] * speed, ISO_BAND[1] * speed, n_freq)


def iso_variance(A: FloatArray, Bq: FloatArray, Cr: FloatArray, Dr: FloatArray, dt: float,
                 wheelbase: float, n_freq: int = 240,
                 weight: FloatArray | None = None, speed: float = ISO_SPEED) -> FloatArray:
    """Variance of the rows ``Cr x + Dr q`` of ``x+ = A x + Bq q`` on the ISO C design road.

    Road velocity one-sided PSD ``(2 pi n0)^2 Gd(n0) V`` (waviness 2: white) in the ISO band
    times V; left and right tracks independent; rear input the front's ``wheelbase / V``
    later. Trapezoid on a log grid of ``n_freq`` frequencies (:func:`iso_frequencies`);
    ``weight`` (n_freq,) multiplies the PSD (a filter's squared gain); ``speed``: the car's,
    m/s (default the design road's 10).
    """
    f = iso_frequencies(n_freq, speed)
    g_v = (2.0 * np.pi * N0) ** 2 * ISO_GD_N0 * speed
    zk = np.exp(2j * np.pi * f * dt)
    H = frequency_response(A, Bq, Cr, zk) + Dr  # (f, rows, 4)
    lag = np.exp(-2j * np.pi * f * wheelbase / speed)[:, None]
    left = H[:, :, 0] + lag * H[:, :, 2]
    right = H[:, :, 1] + lag * H[:, :, 3]
    psd = (np.abs(left) ** 2 + np.abs(right) ** 2) * g_v
    if weight is not None:
        psd = psd * np.asarray(weight)[:, None]
    return np.asarray(np.trapezoid(psd, f, axis=0), dtype=float)


def frequency_response(A: FloatArray, B: FloatArray, C: FloatArray, z: NDArray[np.complex128]
                       ) -> NDArray[np.complex128]:
    """``C (z I - A)^-1 B`` at each ``z``, shape (len(z), rows of C, columns of B).

    Through the complex Schur form ``A = U T U^H`` (backward stable, also for the delay line's
    defective eigenvalues): one triangular solve per frequency, O(n^2) instead of O(n^3).
    """
    T, U = scipy.linalg.schur(A.astype(complex), output="complex")
    Bt, Ct = U.conj().T @ B, C @ U
    eye = np.eye(A.shape[0])
    out = np.empty((z.size, C.shape[0], B.shape[1]), dtype=complex)
    for i, zi in enumerate(z):
        out[i] = Ct @ scipy.linalg.solve_triangular(zi * eye - T, Bt, check_finite=False)
    return out


def simulate_loop(loop: ClosedLoop, lqg: Lqg, q: FloatArray) -> FloatArray:
    """States of ``loop`` over road velocities ``q`` (n, 4), noise-free, each new force
    limited as :class:`controller.design.Lqg` limits it (force and rate); shape (n, N)."""
    A = np.ascontiguousarray(loop.A)
    f0 = A.shape[0] - 4
    u = q @ loop.Bq.T
    xs = np.empty((q.shape[0], A.shape[0]))
    x = np.zeros(A.shape[0])
    lim = lqg.force_limit
    step = lqg.rate_step
    for k in range(q.shape[0]):
        xs[k] = x
        x = A @ x + u[k]
        F = x[f0:]
        if step is not None:
            x[f0:] = lqg.limit(F, prev=xs[k, f0:])
        elif max(F.tolist()) > lim or min(F.tolist()) < -lim:
            x[f0:] = lqg.limit(F)
    return xs


def passive_rows(model: DesignModel, q: FloatArray, speed: float = ISO_SPEED
                 ) -> tuple[FloatArray, FloatArray]:
    """RMS of the 7 rows without force: the bumpy road ``q`` (n, 4) and the ISO C road at
    ``speed`` (m/s)."""
    Cx, _, Dq = row_matrices(model)
    x = np.zeros(model.n_states)
    xs = np.empty((q.shape[0], model.n_states))
    for k in range(q.shape[0]):
        xs[k] = x
        x = model.A @ x + model.Bq @ q[k]
    bumpy = np.sqrt(np.mean((xs @ Cx.T + q @ Dq.T) ** 2, axis=0))
    iso = np.sqrt(iso_variance(model.A, model.Bq, Cx, Dq, model.dt, model.wheelbase,
                               speed=speed))
    return bumpy, iso


def roughness_levels(model: DesignModel, smooth: Lqg, rough: Lqg, noise_var: FloatArray,
                     design_road: FloatArray | None = None, speed: float = ISO_SPEED
                     ) -> tuple[float, float] | None:
    """``(lo, hi)`` of :class:`controller.runtime.RoadAdaptive`'s roughness from the design
    roads (ISO C at ``speed``, m/s), or None when the detector cannot tell them apart.

    ``hi``: a quarter of the ISO C design road's band-passed vertical acceleration variance
    with the rough gain (an ISO B road, a quarter of C's PSD, is already rough); ``lo``: four
    times the largest moving mean square on the bumpy design road with the smooth gain (noise
    included), at least ``hi / 16``.
    """
    from controller.runtime import ROUGH_BAND_HZ, ROUGH_TAU_S

    car = model.full or model
    fs = 1.0 / model.dt
    sos = scipy.signal.butter(2, ROUGH_BAND_HZ, btype="band", fs=fs, output="sos")
    q = bumpy_road(fs, model.wheelbase) if design_road is None else design_road
    loop = closed_loop(car, smooth)
    az = simulate_loop(loop, smooth, q) @ loop.Cr[0] + q @ loop.Dr[0]
    decay = np.exp(-1.0 / (fs * ROUGH_TAU_S))
    r = scipy.signal.lfilter([1.0 - decay], [1.0, -decay], scipy.signal.sosfilt(sos, az) ** 2)
    impulse = scipy.signal.sosfilt(sos, np.r_[1.0, np.zeros(int(fs))])
    floor = float(noise_var[0]) * float(np.sum(impulse**2))
    f = iso_frequencies(speed=speed)
    _, h = scipy.signal.sosfreqz(sos, worN=f, fs=fs)
    road = closed_loop(car, rough)
    iso = iso_variance(road.A, road.Bq, road.Cr[:1], road.Dr[:1], model.dt, model.wheelbase,
                       weight=np.abs(h) ** 2, speed=speed)
    hi = 0.25 * float(iso[0])
    lo = max(4.0 * (float(np.max(r)) + floor), hi / 16.0)
    return (lo, hi) if lo < hi else None
