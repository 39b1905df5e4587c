"""Grey-box identification: fit the full car's physical parameters to the 24 measured IMU FRFs.

The model structure is :mod:`fullcar` (legitimate controller knowledge); the parameters are
unknown. The fit is a weighted nonlinear least squares (``scipy.optimize.least_squares``,
trust-region reflective) on the real and imaginary parts of the complex residuals
``(H_model - H_measured) / sigma`` over the excited bins only, with ``sigma^2`` the FRF
estimate's variance (inverse-variance weights). Positive parameters are fitted as logarithms,
the IMU lever arm (``ex``, ``ey``) and the lateral CG offset ``cg_y`` (a CG off the track's
centre line makes the left and right arms differ; 0 for a symmetric car) linearly in metres.
The model FRF is the exact ZOH discretisation at the sample rate of the 14-state warp-free model
(the static warp mode is invisible to the IMU anyway), so the one-sample structure of the bench
is the model's.

Standard errors come from the Jacobian at the solution, ``cov = s^2 (J^T J)^-1`` with ``s^2`` the
residual variance per degree of freedom, mapped back to physical units (delta method for the
logs). Our Monte Carlo check found these ~1.5x optimistic; treat them as indicative.

Written by hand: the residual assembly and the parametrisation; the optimiser is scipy's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from fullcar import (
    FullCarParams,
    continuous_model,
    imu_output,
    warp_free,
)

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: The fitted parameters, in order (FullCarParams field names; ``track`` is 2 w).
FIT_NAMES: tuple[str, ...] = (
    "ms", "mf", "mr", "kf", "kr", "kt", "cf", "cr", "a", "b", "track", "Iy", "Ix", "ex", "ey",
    "cg_y",
)  # fmt: skip
#: Fitted linearly (metres), all others as logarithms.
LINEAR_NAMES: tuple[str, ...] = ("ex", "ey", "cg_y")


class FrfLike(Protocol):
    """What the fit needs of a :class:`controller.frf.FrfEstimate`."""

    freqs_hz: FloatArray
    H: ComplexArray
    variance: FloatArray
    outputs: str


@dataclass(frozen=True)
class GreyBoxResult:
    """The outcome of :func:`fit_greybox`.

    Attributes
    ----------
    params : FullCarParams
        The fitted vehicle (unfitted fields, e.g. ``zmax`` and ``ez``, from the initial guess).
    stderr : dict of str to float
        Standard error of each fitted parameter, in its own SI unit.
    cost : float
        Final cost ``0.5 * sum(r^2)`` of the weighted residuals.
    n_iter : int
        Function evaluations used by the optimiser.
    jacobian_condition : float
        Condition number of the Jacobian at the solution, columns scaled to unit norm.
    fit_time_s : float
        Wall time of the fit, s.
    n_residuals : int
        Number of real residuals (2 x the excited complex bins).
    """

    params: FullCarParams
    stderr: dict[str, float]
    cost: float
    n_iter: int
    jacobian_condition: float
    fit_time_s: float = 0.0
    n_residuals: int = 0

    def table(self) -> dict[str, list[float]]:
        """``{name: [estimate, stderr]}`` for the JSON report."""
        return {n: [float(getattr(self.params, n)), float(self.stderr[n])] for n in FIT_NAMES}


def model_frf(p: FullCarParams, freqs_hz: FloatArray, dt: float,
              rates: bool = True) -> ComplexArray:
    """The ZOH-discrete IMU FRF of the warp-free model, shape (nf, 3, 8).

    Parameters
    ----------
    p : FullCarParams
    freqs_hz : ndarray, shape (nf,)
        Frequencies, Hz.
    dt : float
        Sample time, s.
    rates : bool
        True: outputs ``[az, pitch rate, roll rate]``; False: ``[az, theta'', phi'']``.
    """
    A, B = continuous_model(p)
    C, D = imu_output(p, rates=rates)
    Az, Bz, V = warp_free(A, B, p)
    # Modal form of the exact ZOH: Ad = W e^{L dt} W^-1, Bd = W diag((e^{l dt} - 1) / l) W^-1 Bz
    # (the warp-free model has no eigenvalue at 0).
    lam_c, W = np.linalg.eig(Az)
    lam = np.exp(lam_c * dt)
    CW = (C @ V) @ W
    WiB = ((lam - 1.0) / lam_c)[:, None] * np.linalg.solve(W, Bz.astype(complex))
    z = np.exp(2j * np.pi * np.asarray(freqs_hz, dtype=float) * dt)
    G = 1.0 / (z[:, None] - lam[None, :])  # (nf, n)
    return np.matmul(CW[None, :, :] * G[:, None, :], WiB) + D[None, :, :]


def _pack(p: FullCarParams) -> FloatArray:
    return np.array(
        [getattr(p, n) if n in LINEAR_NAMES else math.log(getattr(p, n)) for n in FIT_NAMES]
    )


def _unpack(theta: FloatArray, base: FullCarParams) -> FullCarParams:
    values = {
        n: float(t) if n in LINEAR_NAMES else float(np.exp(t)) for n, t in zip(FIT_NAMES, theta,
                                                                              strict=True)
    }
    return base.replace(**values)


def _check_frf(frf: FrfLike) -> tuple[FloatArray, ComplexArray, FloatArray]:
    f = np.asarray(frf.freqs_hz, dtype=float)
    H = np.asarray(frf.H, dtype=complex)
    var = np.asarray(frf.variance, dtype=float)
    if H.ndim != 3 or H.shape[1:] != (3, 8) or H.shape[0] != f.size:
        raise ValueError(f"FRF H of shape {H.shape}: expected ({f.size}, 3, 8)")
    if var.shape != H.shape:
        raise ValueError(f"FRF variance of shape {var.shape}: expected {H.shape}")
    return f, H, var


def fit_greybox(
    frf: FrfLike,
    initial: FullCarParams,
    rate_hz: float,
    *,
    max_nfev: int = 200,
    freq_range_hz: tuple[float, float] = (0.0, math.inf),
) -> GreyBoxResult:
    """Fit the 15 physical parameters to the measured FRFs.

    Parameters
    ----------
    frf : FrfEstimate
        Measured FRFs ``H (nf, 3, 8)`` with ``variance (nf, 3, 8)``; NaN where not excited.
    initial : FullCarParams
        Starting guess (the user's nominal vehicle); also supplies ``zmax`` and ``ez``.
    rate_hz : float
        Sample rate of the measurement, Hz.
    max_nfev : int
        Evaluation budget of the optimiser.
    freq_range_hz : (float, float)
        Only bins inside this band are fitted.

    Returns
    -------
    GreyBoxResult
    """
    if not rate_hz > 0:
        raise ValueError(f"rate_hz={rate_hz!r}: expected a sample rate > 0 Hz")
    f, H, var = _check_frf(frf)
    rates = getattr(frf, "outputs", "rates") != "accelerations"
    dt = 1.0 / rate_hz
    band = (f > freq_range_hz[0]) & (f <= freq_range_hz[1]) & (f < 0.5 * rate_hz)
    mask = np.isfinite(H) & np.isfinite(var) & band[:, None, None]
    if mask.sum() < 2 * len(FIT_NAMES):
        raise ValueError(f"FRF has {int(mask.sum())} excited bins: expected at least "
                         f"{2 * len(FIT_NAMES)} to fit {len(FIT_NAMES)} parameters")
    # Floor tiny variances (noise-free estimates) so no bin gets an infinite weight.
    v = var[mask]
    floor = 1e-9 * float(np.mean(np.abs(H[mask]) ** 2))
    positive = v[v > 0]
    if positive.size:
        floor = max(floor, 1e-6 * float(np.median(positive)))
    sigma = np.sqrt(np.maximum(v, floor) / 2.0)  # real and imaginary parts each carry var/2
    bins = np.flatnonzero(mask.any(axis=(1, 2)))
    sub_mask = mask[bins]
    fb = f[bins]
    Hm = H[mask]

    def residuals(theta: FloatArray) -> FloatArray:
        try:
            p = _unpack(theta, initial)
        except ValueError:
            return np.full(2 * Hm.size, 1e6)
        r = (model_frf(p, fb, dt, rates)[sub_mask] - Hm) / sigma
        return np.concatenate([r.real, r.imag])

    t0 = time.perf_counter()
    theta0 = _pack(initial)
    scale = np.ones_like(theta0)
    res: Any = scipy.optimize.least_squares(
        residuals, theta0, method="trf", x_scale=scale, max_nfev=max_nfev,
        xtol=1e-10, ftol=1e-10, gtol=1e-10,
    )
    elapsed = time.perf_counter() - t0
    p_hat = _unpack(res.x, initial)
    J = np.asarray(res.jac)
    m, n = J.shape
    s2 = 2.0 * float(res.cost) / max(m - n, 1)
    col = np.linalg.norm(J, axis=0)
    col[col == 0] = 1.0
    Jn = J / col
    cond = float(np.linalg.cond(Jn))
    cov_n = np.linalg.pinv(Jn.T @ Jn) * s2
    se_theta = np.sqrt(np.maximum(np.diag(cov_n), 0.0)) / col
    stderr = {}
    for name, se in zip(FIT_NAMES, se_theta, strict=True):
        value = float(getattr(p_hat, name))
        stderr[name] = float(se) if name in LINEAR_NAMES else abs(value) * float(se)
    return GreyBoxResult(
        params=p_hat,
        stderr=stderr,
        cost=float(res.cost),
        n_iter=int(res.nfev),
        jacobian_condition=cond,
        fit_time_s=elapsed,
        n_residuals=int(m),
    )
