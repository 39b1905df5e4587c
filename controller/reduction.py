"""Balanced truncation of the identified model by its Hankel singular values.

Uses slycot's SLICOT routines directly, in discrete time (``DICO='D'``): AB09MD (square-root
balanced truncation) and AB09ND (singular perturbation approximation), both of which
split off the unstable or marginal part (``|z| >= alpha = 1``), keep it unchanged and balance only
the stable part (Hsu & Hou 1991); the Hankel singular values reported are the stable part's.
python-control's ``balred`` is not used because in 0.10.2 it hard-codes ``DICO='C'`` (it would
treat a discrete model as continuous) and its ``hsvd`` refuses discrete systems. Nothing is
written here but the scaling and the order criterion.

Scaling: the Hankel singular values depend on the units, and this model mixes m/s and N inputs and
m/s^2 and rad/s outputs. ``input_scale`` (e.g. each input's RMS in the excitation) and
``output_scale`` (e.g. each output's noise std) make them comparable: the reduction is done on
``diag(1/output_scale) G diag(input_scale)`` and scaled back. The bound
``||G - G_r||_inf <= 2 sum(discarded hsv)`` then holds for the scaled system.

Order criterion (``order=None``): the smallest ``r`` with ``2 * sum(hsv[r:]) <= tol``, i.e. the
guaranteed H-infinity error of the scaled model stays below ``tol``; ``tol=None`` means
``1e-3 * hsv[0]``.
"""

from __future__ import annotations

import numpy as np
import slycot
from numpy.typing import NDArray

from fullcar import StateSpace

FloatArray = NDArray[np.float64]


def _scales(scale: FloatArray | None, n: int, name: str) -> FloatArray:
    if scale is None:
        return np.ones(n)
    s = np.asarray(scale, dtype=float).reshape(-1)
    if s.shape != (n,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ValueError(f"{name}={scale!r}: expected {n} finite values > 0")
    return s


def _scaled(ss: StateSpace, input_scale: FloatArray | None, output_scale: FloatArray | None
            ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    si = _scales(input_scale, ss.B.shape[1], "input_scale")
    so = _scales(output_scale, ss.C.shape[0], "output_scale")
    return (ss.A, ss.B * si[None, :], ss.C / so[:, None], ss.D * si[None, :] / so[:, None], si, so)


def _dico(ss: StateSpace) -> tuple[str, float]:
    return ("D", 1.0) if ss.dt > 0 else ("C", 0.0)


def hankel_singular_values(ss: StateSpace, *, input_scale: FloatArray | None = None,
                           output_scale: FloatArray | None = None) -> FloatArray:
    """Hankel singular values of the stable part of ``ss`` (scaled), descending, shape (n_s,)."""
    A, B, C, _, _, _ = _scaled(ss, input_scale, output_scale)
    dico, alpha = _dico(ss)
    n, m = B.shape
    p = C.shape[0]
    _, _, _, _, ns, hsv = slycot.ab09md(dico, "B", "N", n, m, p, A.copy(), B.copy(), C.copy(),
                                         alpha=alpha, nr=n, tol=0.0)
    return np.asarray(hsv[:ns], dtype=float)


def choose_order(hsv: FloatArray, tol: float | None = None) -> int:
    """Smallest ``r`` with ``2 * sum(hsv[r:]) <= tol`` (``tol`` None: ``1e-3 * hsv[0]``)."""
    h = np.asarray(hsv, dtype=float)
    if h.size == 0:
        return 0
    t = 1e-3 * h[0] if tol is None else float(tol)
    tail = 2.0 * np.concatenate([np.cumsum(h[::-1])[::-1], [0.0]])  # tail[r] = 2 sum(h[r:])
    return int(np.argmax(tail <= t))


def balanced_truncation(
    ss: StateSpace,
    order: int | None = None,
    *,
    tol: float | None = None,
    method: str = "truncate",
    input_scale: FloatArray | None = None,
    output_scale: FloatArray | None = None,
) -> tuple[StateSpace, FloatArray]:
    """Reduce ``ss`` by balanced truncation.

    Parameters
    ----------
    ss : fullcar.StateSpace
        Discrete (or continuous) model, e.g. from :func:`controller.blackbox.fit_common_poles`.
    order : int or None
        States to keep (plus any unstable ones). None: :func:`choose_order` on the (scaled)
        Hankel singular values with ``tol``.
    tol : float or None
        Bound on ``2 * sum(discarded hsv)`` of the scaled system (see the module docstring).
    method : str
        ``"truncate"`` (balanced truncation; matches high frequencies, DC within the bound) or
        ``"matchdc"`` (singular perturbation, SLICOT AB09ND; in discrete time it
        does not match the DC gain exactly, but it keeps the same bound).
    input_scale, output_scale : ndarray, shape (m,) and (p,), optional
        Units to balance in (input RMS levels, output noise levels).

    Returns
    -------
    reduced : fullcar.StateSpace
        Same ``dt``, inputs and outputs (unscaled).
    hsv : ndarray
        Hankel singular values of the (scaled) stable part, descending.
    """
    if method not in ("truncate", "matchdc"):
        raise ValueError(f"method={method!r}: expected 'truncate' or 'matchdc'")
    A, B, C, D, si, so = _scaled(ss, input_scale, output_scale)
    hsv = hankel_singular_values(ss, input_scale=input_scale, output_scale=output_scale)
    n_unstable = ss.n_states - hsv.size
    r = choose_order(hsv, tol) + n_unstable if order is None else int(order)
    if not n_unstable <= r <= ss.n_states or r < 1:
        raise ValueError(f"order={order!r}: expected {max(n_unstable, 1)}..{ss.n_states} "
                         f"({n_unstable} unstable states are always kept)")
    if r >= ss.n_states:
        return ss, hsv
    dico, alpha = _dico(ss)
    n, m = B.shape
    p = C.shape[0]
    if method == "truncate":
        nr, Ar, Br, Cr, _, _ = slycot.ab09md(dico, "B", "N", n, m, p, A.copy(), B.copy(),
                                             C.copy(), alpha=alpha, nr=r, tol=0.0)
        Dr = D
    else:
        nr, Ar, Br, Cr, Dr, _, _ = slycot.ab09nd(dico, "B", "N", n, m, p, A.copy(), B.copy(),
                                                 C.copy(), D.copy(), alpha=alpha, nr=r,
                                                 tol1=0.0, tol2=0.0)
    Ar, Br, Cr, Dr = (np.asarray(x, dtype=float) for x in (Ar[:nr, :nr], Br[:nr], Cr[:, :nr], Dr))
    return StateSpace(Ar, Br / si[None, :], Cr * so[:, None], Dr * so[:, None] / si[None, :],
                      ss.dt), hsv
