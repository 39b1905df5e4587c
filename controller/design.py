"""LQG assembly: design model, weights, the weight searches; the runtime LQG is
:mod:`controller.runtime`.

Two routes (``method``):

* ``grey-box`` (default): the design model is the fitted physical full car in its 14 warp-free
  coordinates. The LQR cost weights the body accelerations at the CG (through the output
  equation, with the force feed-through cross term), the relative tyre loads ``eta_i``, the
  relative suspension deflections ``mu_i = x_i / zmax`` and the forces. Without ``weights`` the
  design is road-adaptive (:func:`adaptive_lqg`): a smooth-road and a rough-road gain on one
  observer, each weight set found by :mod:`controller.minimax` on the design model, blended by
  :class:`RoadAdaptive`. With ``weights``: one gain, its deflection weight raised (x4, then
  bisection in log scale) until the paper's bumpy road (h = 0.1 m, lambda = 20 m, 20 m/s, right
  track 1.0 m behind the left, rear tau = (a + b) / V behind the front), simulated on the design
  model in closed loop with the LQG and the actuator limit, gives ``peak_mu <= 0.9``.
* ``black-box`` (the paper's baseline): the states of an identified model are not physical, so
  only the IMU outputs can be weighted: vertical acceleration at the IMU and the pitch and roll
  accelerations (forward difference of the identified rate outputs), plus a fixed force weight
  (:data:`BLACKBOX_FORCE_WEIGHT`, chosen so that the sedan's bumpy-road peak_mu is about 0.85; no
  deflection is computable, so no search).

The observer is :mod:`controller.kalman` (road velocity as process noise, IMU noise from the
calibration). Written by hand: the glue, the weights and the rattle-space search; Riccati
solutions are python-control's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from controller.design_model import (  # noqa: F401  (re-exported)
    DesignModel,
    blackbox_design_model,
    physical_design_model,
    road_state_model,
)
from controller.design_road import (  # noqa: F401  (re-exported)
    BLACKBOX_DEFLECTION_HIGHPASS_HZ,
    blackbox_deflection_estimate,
    bumpy_road,
    simulate_design,
)
from controller.kalman import design_kalman
from controller.lqr import LqrGain, dlqr_gain, output_cost
from controller.runtime import Lqg, RoadAdaptive, box_project  # noqa: F401  (re-exported)
from controller.weights import (  # noqa: F401  (re-exported)
    ROAD_VELOCITY_STD,
    TUNED_WEIGHTS,
    DesignWeights,
    default_weights,
)
from fullcar import FullCarParams

FloatArray = NDArray[np.float64]

#: Force weight of the black-box route, per (kN)^2 (cost otherwise in (m/s^2)^2, (rad/s^2)^2).
BLACKBOX_FORCE_WEIGHT = 0.1
#: Black-box route: first force weight of the peak_mu scan, per (kN)^2.
BLACKBOX_FORCE_START = 0.01
#: Black-box route: acceleration weights [az, pitch, roll] (pitch raised: the rear rattle space
#: on the bumpy road is spent by pitch; see docs/control.md).
BLACKBOX_ACC_WEIGHTS = (1.0, 4.0, 4.0)


@dataclass(frozen=True)
class DesignReport:
    """What the design did: the final weights and the design-model bumpy response; for the
    road-adaptive default also the rough-road gain's weights and the detector's levels."""

    weights: DesignWeights
    peak_mu: float
    peak_force_n: float
    rms: dict[str, float]
    iterations: int
    spectral_radius: float
    rough_weights: DesignWeights | None = None
    roughness_levels: tuple[float, float] | None = None


def build_lqg(model: DesignModel, noise_var: FloatArray, W: FloatArray, Rf: FloatArray,
              road_std: float | FloatArray, force_limit: float, state_noise: float = 0.0,
              road_corr_s: float = 0.0, road_gm_std: float = 0.0,
              road_lr_corr: float = 0.0) -> tuple[Lqg, LqrGain]:
    """The LQG for output weights ``W`` (r,) and force weights ``Rf`` (4,) on ``model``.

    ``road_std``: observer road-velocity std per sample, m/s (a scalar or one per corner),
    white. ``road_corr_s > 0`` adds a Gauss-Markov road-velocity state per corner
    (:func:`controller.design_model.road_state_model`, driving std ``road_gm_std``) to the
    observer *and* the regulator (whose gain on it is a feed-forward of the estimated road).
    ``road_lr_corr``: left/right correlation of the white road velocity on each axle.
    """
    std = np.broadcast_to(np.asarray(road_std, dtype=float), (4,))
    if not 0.0 <= road_lr_corr < 1.0:
        raise ValueError(f"road_lr_corr {road_lr_corr!r}: expected 0 <= value < 1")
    corr = np.eye(4)
    corr[0, 1] = corr[1, 0] = corr[2, 3] = corr[3, 2] = road_lr_corr  # FL-FR, RL-RR
    road_cov = np.outer(std, std) * corr
    if road_corr_s > 0:
        aug = road_state_model(model, road_corr_s)
        Bw = np.hstack([np.vstack([model.Bq, np.zeros((4, 4))]), aug.Bq])
        Qw = np.zeros((8, 8))
        Qw[:4, :4] = road_cov
        Qw[4:, 4:] = np.diag(np.full(4, road_gm_std**2))
    else:
        aug, Bw, Qw = model, model.Bq, road_cov
    Q, R, N = output_cost(aug.Cz, aug.Dz, W, Rf)
    gain = dlqr_gain(aug.A, aug.Bf, Q, R, N)
    kf = design_kalman(aug.A, aug.Bf, Bw, aug.C, aug.Df, Qw,
                       np.asarray(noise_var, dtype=float), state_noise=state_noise)
    H = R + aug.Bf.T @ gain.S @ aug.Bf
    return Lqg(kf=kf, K=gain.K, force_limit=force_limit, H=0.5 * (H + H.T)), gain


def _weights_vectors(model: DesignModel, w: DesignWeights) -> tuple[FloatArray, FloatArray]:
    W = np.zeros(len(model.z_names))
    W[:3] = w.acc
    axle = np.array([1.0, 1.0, 0.0, 0.0])
    eta, mu = model.index("eta"), model.index("mu")
    if eta:
        W[eta] = w.eta * (axle + (1 - axle) * w.eta_rear_ratio)
    if mu:
        W[mu] = w.mu * (axle + (1 - axle) * w.mu_rear_ratio)
    return W, np.full(4, w.force * 1e-6)


#: ``builder(model, noise_var, W, Rf, weights, force_limit) -> (Lqg, LqrGain)``.
Builder = Callable[[DesignModel, FloatArray, FloatArray, FloatArray, DesignWeights, float],
                   tuple[Lqg, LqrGain]]


def _plain_builder(model: DesignModel, noise_var: FloatArray, W: FloatArray, Rf: FloatArray,
                   w: DesignWeights, force_limit: float) -> tuple[Lqg, LqrGain]:
    return build_lqg(model, noise_var, W, Rf, w.road_std_vector(), force_limit, w.state_noise,
                     w.road_corr_s, w.road_gm_std, w.road_lr_corr)


def plain_lqg(model: DesignModel, noise_var: FloatArray, w: DesignWeights,
              force_limit: float = 5000.0) -> Lqg:
    """The plain LQG for the weight set ``w`` as it is (no search)."""
    W, Rf = _weights_vectors(model, w)
    return _plain_builder(model, noise_var, W, Rf, w, force_limit)[0]


def _evaluate(model: DesignModel, noise_var: FloatArray, w: DesignWeights, q: FloatArray,
              force_limit: float, builder: Builder = _plain_builder,
              nominal: FullCarParams | None = None
              ) -> tuple[Lqg, LqrGain, float, dict[str, FloatArray]]:
    W, Rf = _weights_vectors(model, w)
    lqg, gain = builder(model, noise_var, W, Rf, w, force_limit)
    sim = simulate_design(model, lqg, q)
    mu = model.index("mu")
    if mu:
        peak_mu = float(np.max(np.abs(sim["z"][:, mu])))
    elif nominal is not None:
        sim["mu_estimate"] = blackbox_deflection_estimate(sim["y"], q, model.dt, nominal)
        peak_mu = float(np.max(np.abs(sim["mu_estimate"])))
    else:
        peak_mu = float("nan")
    return lqg, gain, peak_mu, sim


def _search(model: DesignModel, noise_var: FloatArray, w: DesignWeights, q: FloatArray,
            force_limit: float, field_name: str, target: float, max_iter: int,
            builder: Builder, nominal: FullCarParams | None
            ) -> tuple[tuple[Lqg, LqrGain, float, dict[str, FloatArray]], DesignWeights, int]:
    """Raise the weight ``field_name`` (x4) until peak_mu <= target, then bisect (log scale)."""
    def run(weights: DesignWeights) -> tuple[Lqg, LqrGain, float, dict[str, FloatArray]]:
        return _evaluate(model, noise_var, weights, q, force_limit, builder, nominal)

    lo: float | None = None
    hi_w = w
    best = run(hi_w)
    it = 1
    while best[2] > target and it < max_iter:
        lo = getattr(hi_w, field_name)
        hi_w = replace(hi_w, **{field_name: getattr(hi_w, field_name) * 4.0})
        best = run(hi_w)
        it += 1
    if lo is not None and best[2] <= target:
        hi = getattr(hi_w, field_name)
        for _ in range(4):
            if it >= max_iter:
                break
            mid = float(np.sqrt(lo * hi))
            trial_w = replace(w, **{field_name: mid})  # type: ignore[arg-type]
            trial = run(trial_w)
            it += 1
            if trial[2] <= target:
                hi, best, hi_w = mid, trial, trial_w
            else:
                lo = mid
    return best, hi_w, it


def design_lqg(model: DesignModel, noise_var: FloatArray, *, method: str = "grey-box",
               weights: DesignWeights | None = None, force_limit: float = 5000.0,
               design_road: FloatArray | None = None, max_iter: int = 12,
               nominal: FullCarParams | None = None, preview_speed: float | None = None,
               force_rate_limit: float | None = None) -> tuple[Lqg, DesignReport]:
    """Design the LQG on ``model``.

    Parameters
    ----------
    model : DesignModel
    noise_var : ndarray, shape (3,)
        IMU noise variance per output (from the calibration).
    method : {"grey-box", "black-box"}
        Grey-box: physical cost with the peak_mu search over the deflection weight.
        Black-box: acceleration-only cost; with ``nominal`` the force weight is raised from
        :data:`BLACKBOX_FORCE_WEIGHT` until the estimated design-road peak_mu
        (:func:`blackbox_deflection_estimate`) is at most ``weights.blackbox_target_peak_mu``;
        without it, the fixed :data:`BLACKBOX_FORCE_WEIGHT` (no check possible).
    weights : DesignWeights, optional
        Default :func:`default_weights` for the measured noise (the preview set with
        ``preview_speed``).
    force_limit : float
        Actuator saturation, N.
    design_road : ndarray (n, 4), optional
        Road velocities for the search; default :func:`bumpy_road` for the model's wheelbase
        (at ``preview_speed`` if given, else 20 m/s).
    max_iter : int
        Search budget (designs).
    nominal : FullCarParams, optional
        The user's nominal vehicle (geometry and rattle space for the black-box check).
    preview_speed : float, optional
        Vehicle speed, m/s: design the wheelbase-preview LQG of :mod:`controller.preview`
        (grey-box only).
    force_rate_limit : float, optional
        The actuators' rate limit, N/s: the default design's search simulates its commands
        held to it, as the runtime holds them (:attr:`Lqg.rate_step`).
    """
    if not force_limit > 0:
        raise ValueError(f"force_limit={force_limit!r}: expected a force > 0 N")
    if method not in ("grey-box", "black-box"):
        raise ValueError(f"method={method!r}: expected 'grey-box' or 'black-box'")
    w = weights or default_weights(noise_var, preview=preview_speed is not None)
    speed = 20.0 if preview_speed is None else float(preview_speed)
    q = (design_road if design_road is not None
         else bumpy_road(1.0 / model.dt, model.wheelbase, speed=speed))
    builder: Builder = _plain_builder
    if preview_speed is not None:
        from controller.preview import preview_builder

        builder = preview_builder(speed)
    if method == "black-box" or not model.index("mu"):
        if preview_speed is not None:
            raise ValueError("preview_speed: the preview LQG needs the grey-box model "
                             "(physical road inputs per corner)")
        acc = np.asarray(w.acc if weights is not None else BLACKBOX_ACC_WEIGHTS,
                         dtype=float)[: len(model.z_names)]

        def bb_builder(m: DesignModel, nv: FloatArray, W: FloatArray, Rf: FloatArray,
                       ww: DesignWeights, lim: float) -> tuple[Lqg, LqrGain]:
            return build_lqg(m, nv, acc, np.full(4, ww.force * 1e-6), ww.road_std_vector(),
                             lim, ww.state_noise)

        if nominal is None:
            start = replace(w, force=BLACKBOX_FORCE_WEIGHT, mu=0.0)
            best = _evaluate(model, noise_var, start, q, force_limit, bb_builder)
            return best[0], _report(model, start, best[2], best[3], 1, best[1])
        # The estimated peak_mu is not monotone in the force weight (a soft controller lets
        # the wheels hop): scan upwards (x2) from a low weight, keep the first that meets the
        # target, else the lowest estimate seen.
        trials = []
        for j in range(max_iter):
            trial_w = replace(w, force=BLACKBOX_FORCE_START * 2.0**j, mu=0.0)
            trials.append((_evaluate(model, noise_var, trial_w, q, force_limit, bb_builder,
                                     nominal), trial_w))
            if trials[-1][0][2] <= w.blackbox_target_peak_mu:
                break
        best, final_w = min(trials, key=lambda t: t[0][2])
        return best[0], _report(model, final_w, best[2], best[3], len(trials), best[1])
    if weights is None and preview_speed is None:
        step = None if force_rate_limit is None else force_rate_limit * model.dt
        return _minimax_design(model, noise_var, q, force_limit, step)
    best, final_w, it = _search(model, noise_var, w, q, force_limit, "mu", w.target_peak_mu,
                                max_iter, builder, None)
    report = _report(model, final_w, best[2], best[3], it, best[1])
    if weights is not None or preview_speed is None:
        return best[0], report
    from controller.preview import adaptive_preview_lqg

    step = None if force_rate_limit is None else force_rate_limit * model.dt
    lqg, rough_w, levels, spent = adaptive_preview_lqg(model, noise_var, best[0], final_w,
                                                       force_limit, speed, step, q)
    return lqg, replace(report, rough_weights=rough_w, roughness_levels=levels,
                        iterations=it + spent)


def _minimax_design(model: DesignModel, noise_var: FloatArray, q: FloatArray,
                    force_limit: float, rate_step: float | None) -> tuple[Lqg, DesignReport]:
    """The default grey-box design (:mod:`controller.minimax`): the smooth-road gain by the
    minimax on the bumpy design road, the rough-road gain by the minimax of the ISO C design
    road's rows over passive, one observer, blended by the road's roughness
    (:class:`RoadAdaptive`)."""
    from controller.minimax import ROUGH_EVALUATIONS, minimax_weights, rough_start

    def build(w: DesignWeights) -> Lqg:
        lqg = plain_lqg(model, noise_var, w, force_limit)
        lqg.rate_step = rate_step
        return lqg

    smooth = minimax_weights(model, noise_var, build, design_road=q,
                             iso_margin=None)
    rough = minimax_weights(model, noise_var, build, rough_start(smooth.weights),
                            ROUGH_EVALUATIONS, q, iso_margin=None, observer=False,
                            road="iso-C")
    lqg, report = adaptive_lqg(model, noise_var, smooth.weights, rough.weights, force_limit,
                               rate_step, q)
    peak_mu = smooth.peak_mu if report.roughness_levels else rough.peak_mu  # 15-state twin
    return lqg, replace(report, peak_mu=peak_mu,
                        iterations=smooth.evaluations + rough.evaluations + 2)


def adaptive_lqg(model: DesignModel, noise_var: FloatArray, smooth: DesignWeights,
                 rough: DesignWeights, force_limit: float = 5000.0,
                 rate_step: float | None = None, design_road: FloatArray | None = None
                 ) -> tuple[Lqg, DesignReport]:
    """The road-adaptive LQG of two weight sets on ``model``, as they are (no search).

    The smooth-road gain of ``smooth``, the rough-road gain of ``rough`` (the same observer:
    the observer fields of ``rough`` are not used), the detector's levels from the design
    roads (:func:`controller.design_loop.roughness_levels`); the rough gain alone when the
    detector cannot tell the roads apart. ``rate_step``: :attr:`Lqg.rate_step`, N per tick.
    The oracle uses it: the identified design's weights on the true model.
    """
    from controller.design_loop import roughness_levels

    q = (design_road if design_road is not None
         else bumpy_road(1.0 / model.dt, model.wheelbase))
    rough = replace(rough, road_std=smooth.road_std, road_lr_corr=smooth.road_lr_corr)
    lqg, gain, peak_mu, sim = _evaluate(model, noise_var, smooth, q, force_limit)
    rough_lqg = plain_lqg(model, noise_var, rough, force_limit)
    levels = roughness_levels(model, lqg, rough_lqg, noise_var, q)
    if levels is None:  # the detector cannot tell the roads apart: the rough gain throughout
        lqg, gain, peak_mu, sim = _evaluate(model, noise_var, rough, q, force_limit)
    else:
        lqg = Lqg(kf=lqg.kf, K=lqg.K, force_limit=force_limit, H=lqg.H,
                  rough=RoadAdaptive(rough_lqg.K, rough_lqg.H, levels, 1.0 / model.dt))
    lqg.rate_step = rate_step
    report = _report(model, smooth if levels else rough, peak_mu, sim, 2, gain)
    return lqg, replace(report, rough_weights=rough, roughness_levels=levels)


def _report(model: DesignModel, w: DesignWeights, peak_mu: float, sim: dict[str, FloatArray],
            iterations: int, gain: LqrGain) -> DesignReport:
    rms = {name: float(np.sqrt(np.mean(sim["z"][:, i] ** 2)))
           for i, name in enumerate(model.z_names)}
    return DesignReport(weights=w, peak_mu=peak_mu,
                        peak_force_n=float(np.max(np.abs(sim["F"]))), rms=rms,
                        iterations=iterations, spectral_radius=gain.spectral_radius)
