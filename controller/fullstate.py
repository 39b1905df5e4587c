"""Full-state LQR: the LQG's regulator fed the true state (no observer, no delay, no preview).

A rung of the ladder of limits between the clairvoyant bound and the LQG: what the LQG's cost
and saturation reach when the state is known exactly at each tick. It needs the true state, so
it runs offline only (:mod:`tools.limits`); this module takes arrays.

Design: the LQR of :func:`controller.design.build_lqg` (same output cost, same cross term) on a
:class:`controller.design_model.DesignModel`, with the same rattle-space search as the LQG: the
deflection weight is raised (x4) until the design road, simulated on the model in closed loop
with this full-state regulator and its saturation, gives ``peak_mu <= target``, then four
log-scale bisection steps. Saturation: the force nearest ``-K x`` in the metric
``H = R + Bf' S Bf`` (:func:`controller.design.box_project`). Written by hand: the loop and the
search; the Riccati solution is python-control's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from controller.design import DesignModel, DesignWeights, _weights_vectors, box_project
from controller.design_model import closed_loop
from controller.design_road import bumpy_road
from controller.lqr import LqrGain, dlqr_gain, output_cost

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FullStateLqr:
    """``F = -K x`` projected onto ``|F_i| <= force_limit`` in the metric ``H``.

    Attributes
    ----------
    K : ndarray, shape (4, n)
    H : ndarray, shape (4, 4)
    force_limit : float
        N.
    weights : DesignWeights
        The weights it was designed with (after the search).
    peak_mu : float
        Its design-road peak relative deflection.
    """

    K: FloatArray
    H: FloatArray
    force_limit: float
    weights: DesignWeights
    peak_mu: float

    def command(self, x: FloatArray) -> FloatArray:
        """The admissible force for the state ``x`` (n,), N (4,)."""
        F = -self.K @ x
        if np.max(np.abs(F)) <= self.force_limit:
            return F
        return box_project(F, self.H, self.force_limit)


def _gain(model: DesignModel, w: DesignWeights) -> tuple[LqrGain, FloatArray]:
    W, Rf = _weights_vectors(model, w)
    Q, R, N = output_cost(model.Cz, model.Dz, W, Rf)
    gain = dlqr_gain(model.A, model.Bf, Q, R, N)
    H = R + model.Bf.T @ gain.S @ model.Bf
    return gain, 0.5 * (H + H.T)


def simulate_full_state(model: DesignModel, K: FloatArray, H: FloatArray, force_limit: float,
                        q: FloatArray) -> dict[str, FloatArray]:
    """Closed loop of the saturated full-state LQR on ``model`` over ``q`` (n, 4), from rest.

    Returns ``{"z": (n, r) performance outputs, "F": (n, 4) forces}``.
    """
    reg = FullStateLqr(K=K, H=H, force_limit=force_limit, weights=DesignWeights(),
                       peak_mu=float("nan"))
    return closed_loop(model, q, lambda _k, x: reg.command(x))


def design_full_state(model: DesignModel, weights: DesignWeights | None = None,
                      force_limit: float = 5000.0, design_road: FloatArray | None = None,
                      max_iter: int = 12) -> FullStateLqr:
    """The full-state LQR on ``model`` with the rattle-space search of the LQG.

    Parameters
    ----------
    model : DesignModel
        Physical (grey-box) design model (it must have the ``mu`` outputs).
    weights : DesignWeights, optional
        Starting weights (default: the LQG's defaults).
    force_limit : float
        N.
    design_road : ndarray (n, 4), optional
        Default: the paper's bumpy road at 20 m/s for the model's wheelbase.
    max_iter : int
        Designs the search may try.
    """
    if not force_limit > 0:
        raise ValueError(f"force_limit={force_limit!r}: expected a force > 0 N")
    mu_idx = model.index("mu")
    if not mu_idx:
        raise ValueError("full-state LQR: the design model has no deflection outputs 'mu'")
    w = weights or DesignWeights()
    q = design_road if design_road is not None else bumpy_road(1.0 / model.dt, model.wheelbase)

    def run(ww: DesignWeights) -> tuple[LqrGain, FloatArray, float]:
        gain, H = _gain(model, ww)
        z = simulate_full_state(model, gain.K, H, force_limit, q)["z"]
        return gain, H, float(np.max(np.abs(z[:, mu_idx])))

    best_w = w
    best = run(w)
    it, lo = 1, None
    while best[2] > w.target_peak_mu and it < max_iter:
        lo = best_w.mu
        best_w = replace(best_w, mu=best_w.mu * 4.0)
        best = run(best_w)
        it += 1
    if lo is not None and best[2] <= w.target_peak_mu:
        hi = best_w.mu
        for _ in range(4):
            if it >= max_iter:
                break
            mid = float(np.sqrt(lo * hi))
            trial = run(replace(w, mu=mid))
            it += 1
            if trial[2] <= w.target_peak_mu:
                hi, best, best_w = mid, trial, replace(w, mu=mid)
            else:
                lo = mid
    gain, H, peak = best
    return FullStateLqr(K=gain.K, H=H, force_limit=force_limit, weights=best_w, peak_mu=peak)
