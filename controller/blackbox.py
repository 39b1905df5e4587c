"""Black-box MIMO rational fit of the 24 FRFs with one common pole set (discrete time).

Method: **z-domain vector fitting** (Gustavsen & Semlyen 1999; discrete form by Wong & Lei 2004),
which *is* Sanathanan-Koerner iteration written in a partial-fraction basis. Each path is
``H_ij(z) = (sum_l c_ijl phi_l(z) + d_ij) / sigma(z)``, ``sigma = 1 + sum_l s_l phi_l(z)`` with
``phi_l = 1/(z - a_l)`` on the current poles (real pairs for complex poles). The linearised problem
``sum c phi + d - H sum s phi = H`` is solved by weighted least squares
``theta = (T' W T)^-1 T' W Y`` (the paper's eq. (19) with the errata fix; solved by QR, never by
the normal equations), the per-path unknowns eliminated by QR so that only the common ``s`` are
solved jointly over all 24 paths ("fast VF"). The zeros of ``sigma`` are the next poles, so the
pole set is shared by construction. Poles outside the unit circle are reflected inside.

Why this and not the paper's polynomial form or a frequency-domain subspace method: a polynomial
in ``z^-1`` of degree 20-30 evaluated on 0.1-40 Hz at 500 Hz (an arc of 0.5 rad near z = 1) is
numerically hopeless, while the partial-fraction basis is well conditioned; the SK/VF step uses
each path on its *own* excited lines (interleaved multisine grids need no interpolation, which the
FRF-matrix subspace method would need), with inverse-variance weights per path and line, and it
yields poles and residues, hence a state-space model, directly. Nothing here is in numpy/scipy or
python-control, so it is written by hand (about 200 lines).

Weights: ``1 / sqrt(variance)`` per path and line (variance smoothed over neighbouring lines of the
same path, since a 6-period sample variance is itself noisy), i.e. the inverse-variance weighted
(equivalently coherence-weighted) least squares of eq. (16)-(19).

Order: by Akaike's criterion on the weighted residual: ``AIC(n) = J(n) + 2 p(n)`` with ``J`` the
inverse-variance weighted squared residual (a chi-square when the model is right) and
``p = n + 24 (n + 1)`` real parameters, minimised over even pole counts in ``orders``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.ndimage
from numpy.typing import NDArray

from controller.frf import FrfEstimate
from fullcar import StateSpace

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

DEFAULT_ORDERS = (14, 16, 18, 20)


@dataclass
class FitReport:
    """What the rational fit did.

    Attributes
    ----------
    order : int
        Number of common poles (the realisation has ``3 * order`` states).
    poles_z : ndarray of complex, shape (order,)
        Discrete poles.
    freqs_hz, damping : ndarray, shape (order,)
        Their continuous equivalents ``s = ln(z) / dt``: ``|s| / 2 pi`` (Hz) and ``-Re s / |s|``.
    chi2_per_dof : float
        ``J / (N - p)``: ~1 (1.25 for a 6-period variance estimate) when noise explains
        the residual.
    aic : float
        ``J + 2 p`` of the chosen order.
    order_scan : dict
        ``{order: aic}`` for each order tried.
    n_iterations : int
        SK/VF iterations run for the chosen order.
    n_data : int
        Real equations (2 x complex path-line values) used.
    """

    order: int
    poles_z: ComplexArray
    freqs_hz: FloatArray
    damping: FloatArray
    chi2_per_dof: float
    aic: float
    order_scan: dict[int, float] = field(default_factory=dict)
    n_iterations: int = 0
    n_data: int = 0


@dataclass
class _Data:
    z: list[ComplexArray]  # per input j: (nk,)
    H: list[ComplexArray]  # per input j: (nk, 3)
    w: list[FloatArray]  # per input j: (nk, 3)


def _prepare(frf: FrfEstimate, band_hz: tuple[float, float] | None, smooth: int) -> _Data:
    if frf.H.ndim != 3 or frf.H.shape[1:] != (3, 8):
        raise ValueError(f"frf.H of shape {frf.H.shape}: expected (nf, 3, 8)")
    f = np.asarray(frf.freqs_hz, dtype=float)
    exc = frf.excited()
    if band_hz is not None:
        exc &= ((f >= band_hz[0]) & (f <= band_hz[1]))[:, None]
    dt = 1.0 / frf.rate_hz
    zs, Hs, ws = [], [], []
    for j in range(8):
        rows = np.flatnonzero(exc[:, j])
        var = np.maximum(frf.variance[rows, :, j], 1e-300)
        if smooth > 1 and rows.size > smooth:
            var = np.exp(scipy.ndimage.uniform_filter1d(np.log(var), smooth, axis=0,
                                                        mode="nearest"))
        zs.append(np.exp(2j * np.pi * f[rows] * dt))
        Hs.append(frf.H[rows, :, j])
        ws.append(np.sqrt(2.0 / var))  # per real component: var / 2
    if sum(z.size for z in zs) < 8:
        raise ValueError("frf: expected excited lines with finite H and variance, found too few")
    return _Data(zs, Hs, ws)


def _split(poles: ComplexArray) -> tuple[FloatArray, list[complex]]:
    """Real poles and the upper-half-plane members of the complex pairs."""
    real = np.real(poles[np.abs(poles.imag) <= 1e-12])
    cplx = [complex(p) for p in poles if p.imag > 1e-12]
    return real, cplx


def _basis(z: ComplexArray, poles: ComplexArray) -> ComplexArray:
    """Real-coefficient partial-fraction basis, shape (nz, n)."""
    real, cplx = _split(poles)
    cols = [1.0 / (z - a) for a in real]
    for a in cplx:
        p1, p2 = 1.0 / (z - a), 1.0 / (z - np.conj(a))
        cols += [p1 + p2, 1j * p1 - 1j * p2]
    return np.stack(cols, axis=1)


def _basis_realisation(poles: ComplexArray) -> tuple[FloatArray, FloatArray]:
    """``(A, b)`` with ``(zI - A)^-1 b`` equal to the basis columns, in _basis's order."""
    real, cplx = _split(poles)
    n = real.size + 2 * len(cplx)
    A = np.zeros((n, n))
    b = np.zeros(n)
    for i, a in enumerate(real):
        A[i, i] = a
        b[i] = 1.0
    k = real.size
    for a in cplx:
        A[k:k + 2, k:k + 2] = [[a.real, a.imag], [-a.imag, a.real]]
        b[k] = 2.0
        k += 2
    return A, b


def _realify(M: ComplexArray) -> FloatArray:
    return np.concatenate([M.real, M.imag], axis=0)


def _stabilise(poles: ComplexArray) -> ComplexArray:
    out = np.where(np.abs(poles) > 1.0, 1.0 / np.conj(poles), poles)
    # Clean near-real poles into exact conjugate pairs or reals.
    out = np.where(np.abs(out.imag) < 1e-10, out.real + 0j, out)
    return np.asarray(out, dtype=complex)


def _path_systems(data: _Data, poles: ComplexArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Batched weighted systems for all 24 paths, zero-padded to a common line count.

    Returns ``Phi_w`` (24, 2 L, n + 1): the basis and the constant, weighted, real and imaginary
    parts stacked; ``h_w`` (24, 2 L): the weighted data; ``hphi_w`` (24, 2 L, n + 1):
    ``-H [phi, 1] w``. Padded rows are zero and do not change any least-squares solution.
    """
    n = poles.size
    L = max(z.size for z in data.z)
    Phi = np.zeros((24, L, n + 1), dtype=complex)
    h = np.zeros((24, L), dtype=complex)
    for j in range(8):
        z = data.z[j]
        if z.size == 0:
            continue
        B = np.hstack([_basis(z, poles), np.ones((z.size, 1))])
        for i in range(3):
            w = data.w[j][:, i]
            Phi[3 * j + i, :z.size] = B * w[:, None]
            h[3 * j + i, :z.size] = data.H[j][:, i]
    hw = h * np.abs(Phi[:, :, -1])
    hphi = -h[:, :, None] * Phi
    return (np.concatenate([Phi.real, Phi.imag], axis=1),
            np.concatenate([hw.real, hw.imag], axis=1),
            np.concatenate([hphi.real, hphi.imag], axis=1))


def _solve_ls(M: FloatArray, rhs: FloatArray) -> FloatArray:
    """Least squares by QR (rank-safe for the well-conditioned partial-fraction basis)."""
    Q, R = np.linalg.qr(M)
    return np.asarray(scipy.linalg.solve_triangular(R, Q.T @ rhs, check_finite=False))


def _pole_step(data: _Data, poles: ComplexArray) -> ComplexArray:
    """One relaxed VF (SK) step: the zeros of the fitted ``sigma`` (Gustavsen 2006)."""
    n = poles.size
    Phi, hw, hphi = _path_systems(data, poles)
    A = np.concatenate([Phi, hphi], axis=2)  # (P, 2L, 2n + 2); unknowns [c, d, s, d_sigma]
    R = np.asarray(np.linalg.qr(A, mode="r"))
    R22 = R[:, n + 1:, n + 1:].reshape(-1, n + 1)
    # Relaxation: the mean of Re sigma over the data is 1 (removes the trivial solution).
    n_lines = sum(z.size for z in data.z)
    sums = np.zeros(n + 1)
    for z in data.z:
        if z.size:
            sums += 3 * np.sum(np.hstack([_basis(z, poles), np.ones((z.size, 1))]).real, axis=0)
    scale = np.sqrt(np.sum(hw**2)) / (3 * n_lines)
    M = np.vstack([R22, scale * sums[None, :]])
    rhs = np.zeros(M.shape[0])
    rhs[-1] = scale * 3 * n_lines
    x = _solve_ls(M, rhs)
    s, d_sigma = x[:n], x[n]
    if abs(d_sigma) < 1e-8:
        d_sigma = 1.0
    Ab, b = _basis_realisation(poles)
    return _stabilise(np.linalg.eigvals(Ab - np.outer(b, s) / d_sigma))


def _residue_step(data: _Data, poles: ComplexArray) -> tuple[FloatArray, FloatArray, float, int]:
    """Per-path residues (3, 8, n) and feedthrough (3, 8); weighted squared residual and N."""
    n = poles.size
    Phi, hw, _ = _path_systems(data, poles)
    Q, R = np.linalg.qr(Phi)
    x = np.linalg.solve(R, np.einsum("pli,pl->pi", Q, hw)[:, :, None])[:, :, 0]  # (24, n + 1)
    J = float(np.sum((np.einsum("pli,pi->pl", Phi, x) - hw) ** 2))
    N = 2 * 3 * sum(z.size for z in data.z)
    x = x.reshape(8, 3, n + 1).transpose(1, 0, 2)
    return x[:, :, :n].copy(), x[:, :, n].copy(), J, N


def _realise(poles: ComplexArray, coef: FloatArray, d: FloatArray, dt: float) -> StateSpace:
    """Row-wise real realisation: for each output, one state (real pole) or two (pair) per pole."""
    real, cplx = _split(poles)
    n = poles.size
    A = np.zeros((3 * n, 3 * n))
    B = np.zeros((3 * n, 8))
    C = np.zeros((3, 3 * n))
    k = 0
    for i in range(3):
        col = 0
        for a in real:
            A[k, k] = a
            B[k] = coef[i, :, col]
            C[i, k] = 1.0
            k += 1
            col += 1
        for a in cplx:
            r = coef[i, :, col] + 1j * coef[i, :, col + 1]
            A[k:k + 2, k:k + 2] = [[a.real, -a.imag], [a.imag, a.real]]
            B[k], B[k + 1] = r.real, r.imag
            C[i, k] = 2.0
            k += 2
            col += 2
    return StateSpace(A, B, C, d.copy(), dt)


def _initial_poles(order: int, band_hz: tuple[float, float], dt: float) -> ComplexArray:
    f = np.geomspace(max(band_hz[0], 0.2), band_hz[1], order // 2)
    s = 2 * np.pi * f * (-0.01 + 1j)
    p = np.exp(s * dt)
    return np.concatenate([p, np.conj(p)]) if order % 2 == 0 else np.concatenate(
        [p, np.conj(p), [0.5 + 0j]])


def _fit_order(data: _Data, order: int, band: tuple[float, float], dt: float,
               n_iter: int, tol: float) -> tuple[ComplexArray, FloatArray, FloatArray, float, int,
                                                 int]:
    poles = _initial_poles(order, band, dt)
    it = 0
    for it in range(1, n_iter + 1):  # noqa: B007
        new = _pole_step(data, poles)
        change = np.max(np.abs(np.sort_complex(new) - np.sort_complex(poles)))
        poles = new
        if change < tol:
            break
    coef, d, J, N = _residue_step(data, poles)
    return poles, coef, d, J, N, it


def fit_common_poles(
    frf: FrfEstimate,
    order: int | None = None,
    *,
    orders: Sequence[int] = DEFAULT_ORDERS,
    band_hz: tuple[float, float] | None = None,
    n_iter: int = 15,
    tol: float = 1e-7,
    smooth: int = 5,
) -> tuple[StateSpace, FitReport]:
    """Fit one discrete MIMO model with a common pole set to all 24 paths.

    Parameters
    ----------
    frf : FrfEstimate
        FRFs with variances; only finite (excited) path-lines are used, each on its own grid.
    order : int or None
        Number of common poles. None: chosen by AIC over ``orders``.
    orders : sequence of int
        Candidate pole counts for the AIC search.
    band_hz : (float, float) or None
        Use only lines in this band, Hz (default: all excited lines).
    n_iter : int
        Maximum SK/VF pole-relocation iterations.
    tol : float
        Stop when the poles move less than this (in z).
    smooth : int
        Lines over which the variance is smoothed (log-mean) for the weights; 1 = none.

    Returns
    -------
    model : fullcar.StateSpace
        Discrete (``dt = 1 / frf.rate_hz``), ``3 * order`` states, inputs ``[q1..q4, F1..F4]``,
        outputs as in ``frf.outputs``. Not minimal: reduce with
        :func:`controller.reduction.balanced_truncation`.
    report : FitReport
    """
    dt = 1.0 / frf.rate_hz
    data = _prepare(frf, band_hz, smooth)
    f_exc = frf.freqs_hz[np.any(frf.excited(), axis=1)]
    band = (float(f_exc.min()), float(f_exc.max())) if band_hz is None else band_hz
    candidates = [int(order)] if order is not None else [int(o) for o in orders]
    for o in candidates:
        if o < 2:
            raise ValueError(f"order={o!r}: expected >= 2 poles")
    best: tuple[float, int, tuple] | None = None
    scan: dict[int, float] = {}
    for o in candidates:
        res = _fit_order(data, o, band, dt, n_iter, tol)
        J, N = res[3], res[4]
        p = o + 24 * (o + 1)
        aic = J + 2.0 * p
        scan[o] = aic
        if best is None or aic < best[0]:
            best = (aic, o, res)
    assert best is not None
    aic, o, (poles, coef, d, J, N, it) = best
    model = _realise(poles, coef, d, dt)
    s = np.log(poles.astype(complex)) / dt
    report = FitReport(
        order=o, poles_z=poles, freqs_hz=np.abs(s) / (2 * np.pi),
        damping=-s.real / np.maximum(np.abs(s), 1e-300),
        chi2_per_dof=J / max(N - (o + 24 * (o + 1)), 1), aic=aic, order_scan=scan,
        n_iterations=it, n_data=N,
    )
    return model, report
