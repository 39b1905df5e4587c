"""Design of the look-ahead preview LQG: LQR feedback, preview feed-forward gains, observer.

The road velocity ``w_k`` (FL FR RL RR, m/s) enters the design model ``x+ = A x + Bq w + Bf F``
as a disturbance known in advance (the look-ahead sensor sees the front road; the rear wheels
meet it one wheelbase later). The classic preview LQR for a known future disturbance: with the
LQR's ``K``, ``S`` and ``H = R + Bf' S Bf`` (output cost with the cross term ``N``),

    F_k = -K x_k - sum_j Kff_j w_{k+j},    Kff_j = H^-1 Bf' (Acl')^j S Bq,   Acl = A - Bf K,

the exact optimum of the infinite-horizon cost for a disturbance known ``J`` ticks ahead and
zero beyond. The gains are per tick ahead, so one design serves every speed and look-ahead
distance; the runtime (:mod:`controller.lookahead`) maps the sensor's samples to ticks.

The 5 kN limit: each tick's force is the admissible force that minimises this law's own
one-step cost-to-go (the LQR's ``Q``-function with the preview term, a quadratic in ``F``
with Hessian ``H``): the projection of the linear law onto the box ``|F_i| <= limit`` in the
``H`` metric (:func:`controller.design.box_project`), not per-actuator clipping, which turns
the force vector and spends the roll and pitch moments. Optionally (``force_margin`` < inf)
the force weight is raised until the design road needs at most that share of the limit. The
deflection weight is raised until the design road (the bumpy road at the design speed, on the
design model, full state and preview) gives ``peak_mu <= target_peak_mu``. Two regulators
(smooth and rough road: ``eta_corner``, ``rough_eta_corner``) and two observers (the Kalman
filter with the road velocity a *known* input and a white residual, ``road_std``,
``rough_road_std``). Written by hand: the recursion, the search and the glue; Riccati
solutions are python-control's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.design_model import DesignModel, closed_loop
from controller.design_road import bumpy_road
from controller.kalman import SteadyStateKalman, design_kalman
from controller.lqr import dlqr_gain, output_cost

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LookaheadWeights:
    """Cost weights and settings of the look-ahead design (outputs as in the LQG's cost).

    Attributes
    ----------
    acc : (float, float, float)
        Heave (m/s^2), pitch and roll (rad/s^2) acceleration weights.
    eta, eta_rear_ratio : float
        Relative tyre-load weight (front) and the rear's relative to it.
    eta_corner, rough_eta_corner : (float, float, float, float)
        Further factors on the tyre-load weight of FL, FR, RL, RR, on a smooth and on a rough
        road (two regulators; :class:`controller.lookahead.RoadPreview` tells which road).
    mu, mu_rear_ratio : float
        Relative deflection weight (front; the search's start) and the rear's ratio.
    force : float
        Force weight per (kN)^2 (the search's start).
    target_peak_mu : float
        Design-road peak relative deflection to reach.
    force_margin : float
        Raise the force weight until the design-road peak force is at most this fraction of
        the force limit (default inf: never; the saturation handles the limit).
    road_std, rough_road_std : float
        Observer: residual road-velocity error std per sample, m/s (the look-ahead estimate's),
        on a smooth and on a rough road (:class:`controller.lookahead.RoadPreview`).
    horizon_s : float
        Longest preview the feed-forward uses, s.
    """

    acc: tuple[float, float, float] = (1.44, 1.89, 11.5)
    eta: float = 3.45
    eta_rear_ratio: float = 1.0
    eta_corner: tuple[float, float, float, float] = (0.444, 2.68, 2.82, 0.566)
    # a rough road is a tyre-load problem: set on ISO C over the three cars (docs/control.md)
    rough_eta_corner: tuple[float, float, float, float] = (37.0, 37.0, 18.5, 18.5)
    mu: float = 0.058
    mu_rear_ratio: float = 1.0
    force: float = 2.27e-3
    target_peak_mu: float = 0.9
    force_margin: float = math.inf
    road_std: float = 0.038
    rough_road_std: float = 0.08
    horizon_s: float = 1.0


@dataclass(frozen=True)
class LookaheadDesign:
    """The gains of one look-ahead design.

    Attributes
    ----------
    K : ndarray, shape (4, n)
        State feedback.
    Kff : ndarray, shape (J, 4, 4)
        ``Kff[j]`` multiplies the road velocities (FL FR RL RR) ``j`` ticks after the force's.
    H : ndarray, shape (4, 4)
        The LQR's Hessian in the force (the saturation metric).
    rough : tuple of ndarray
        ``(K, Kff, H)`` of the rough-road regulator (``rough_eta_corner``).
    kf, kf_rough : SteadyStateKalman
        Observers, road velocity a known input (``road_std``, ``rough_road_std``).
    Bq : ndarray, shape (n, 4)
        Where the road velocity enters the state.
    weights : LookaheadWeights
        After the search.
    peak_force_n, peak_mu : float
        Design-road peaks.
    iterations : int
        Designs the search tried.
    """

    K: FloatArray
    Kff: FloatArray
    H: FloatArray
    rough: tuple[FloatArray, FloatArray, FloatArray]
    kf: SteadyStateKalman
    kf_rough: SteadyStateKalman
    Bq: FloatArray
    weights: LookaheadWeights
    peak_force_n: float
    peak_mu: float
    iterations: int


def _weight_vectors(model: DesignModel, w: LookaheadWeights) -> tuple[FloatArray, FloatArray]:
    W = np.zeros(len(model.z_names))
    W[:3] = w.acc
    axle = np.array([1.0, 1.0, 0.0, 0.0])
    W[model.index("eta")] = (w.eta * (axle + (1 - axle) * w.eta_rear_ratio)
                             * np.asarray(w.eta_corner, dtype=float))
    W[model.index("mu")] = w.mu * (axle + (1 - axle) * w.mu_rear_ratio)
    return W, np.full(4, w.force * 1e-6)


def preview_gains(model: DesignModel, w: LookaheadWeights
                  ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(K, Kff, H)`` of the preview LQR (module docstring) for the weights ``w``."""
    W, Rf = _weight_vectors(model, w)
    Q, R, N = output_cost(model.Cz, model.Dz, W, Rf)
    gain = dlqr_gain(model.A, model.Bf, Q, R, N)
    H = R + model.Bf.T @ gain.S @ model.Bf
    H = 0.5 * (H + H.T)
    Acl_T = (model.A - model.Bf @ gain.K).T
    J = max(1, round(w.horizon_s / model.dt))
    Hinv_B = np.linalg.solve(H, model.Bf.T)
    Kff = np.empty((J, 4, model.Bq.shape[1]))
    G = gain.S @ model.Bq
    for j in range(J):
        Kff[j] = Hinv_B @ G
        G = Acl_T @ G
    return gain.K, Kff, H


def simulate_preview(model: DesignModel, K: FloatArray, Kff: FloatArray,
                     q: FloatArray) -> dict[str, FloatArray]:
    """Full-state, full-preview closed loop on ``model`` over road velocities ``q`` (n, 4),
    unsaturated (what the design asks of the actuators). Returns ``z`` (n, r), ``F`` (n, 4)."""
    J = Kff.shape[0]
    qpad = np.vstack([q, np.zeros((J + 1, 4))])
    Kff_flat = Kff.transpose(1, 0, 2).reshape(4, -1)  # (4, J*4) against q[k:k+J].ravel()
    return closed_loop(model, q,
                       lambda k, x: -K @ x - Kff_flat @ qpad[k + 1:k + 1 + J].ravel())


def design_lookahead(model: DesignModel, noise_var: FloatArray,
                     weights: LookaheadWeights | None = None, force_limit: float = 5000.0,
                     speed: float = 20.0, design_road: FloatArray | None = None,
                     max_iter: int = 16) -> LookaheadDesign:
    """The look-ahead design on ``model`` (grey-box: it needs the ``eta`` and ``mu`` outputs).

    Parameters
    ----------
    model : DesignModel
    noise_var : ndarray, shape (3,)
        IMU noise variance per output (the calibration's).
    weights : LookaheadWeights, optional
        Starting weights (default :class:`LookaheadWeights`).
    force_limit : float
        Actuator saturation, N.
    speed : float
        Speed of the design road, m/s.
    design_road : ndarray (n, 4), optional
        Road velocities for the search (default: the bumpy road at ``speed``).
    max_iter : int
        Designs the search may try: the force weight x2 while the peak force is too high, the
        deflection weight x2 while peak_mu is too high.
    """
    if not force_limit > 0:
        raise ValueError(f"force_limit={force_limit!r}: expected a force > 0 N")
    if not model.index("mu") or not model.index("eta"):
        raise ValueError("look-ahead design: expected the grey-box model (eta and mu outputs)")
    w = weights or LookaheadWeights()
    q = (design_road if design_road is not None
         else bumpy_road(1.0 / model.dt, model.wheelbase, speed=speed))
    mu_idx = model.index("mu")
    it = 0
    while True:
        K, Kff, H = preview_gains(model, w)
        sim = simulate_preview(model, K, Kff, q)
        it += 1
        peak_f = float(np.max(np.abs(sim["F"])))
        peak_mu = float(np.max(np.abs(sim["z"][:, mu_idx])))
        f_bad = peak_f > w.force_margin * force_limit
        mu_bad = peak_mu > w.target_peak_mu
        if not (f_bad or mu_bad) or it >= max_iter:
            break
        w = replace(w, force=w.force * (2.0 if f_bad else 1.0), mu=w.mu * (2.0 if mu_bad else 1.0))
    kf, kf_rough = (design_kalman(model.A, model.Bf, model.Bq, model.C, model.Df,
                                  np.eye(4) * std**2, np.asarray(noise_var, dtype=float))
                    for std in (w.road_std, w.rough_road_std))
    rough = preview_gains(model, replace(w, eta_corner=w.rough_eta_corner))
    return LookaheadDesign(K=K, Kff=Kff, H=H, rough=rough, kf=kf, kf_rough=kf_rough,
                           Bq=model.Bq, weights=w, peak_force_n=peak_f, peak_mu=peak_mu,
                           iterations=it)


def lqg_and_lookahead(lqg_job: Callable[[], Any], model: DesignModel, noise_var: FloatArray,
                      weights: LookaheadWeights, force_limit: float, speed: float
                      ) -> tuple[Any, LookaheadDesign]:
    """The LQG's design job and the look-ahead design (one job of the child process)."""
    return lqg_job(), design_lookahead(model, noise_var, weights, force_limit, speed)
