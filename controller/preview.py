"""Wheelbase-preview LQG: the rear wheels meet the road the front wheels met ``tau`` earlier.

At a known speed ``V`` the rear road input is the front one delayed by ``tau = (a + b) / V``
(exact for the bench's roads, which put each rear wheel on its front wheel's track). The design
model (14 warp-free states) is augmented with a delay line ``d_1 .. d_{N+1}`` (2 each) of past
front road velocities, ``d_{j+1}+ = d_j``; the rear road input is ``(1 - f) d_N + f d_{N+1}``
with ``tau / dt = N + f`` (linear interpolation of a fractional delay). The front road velocity
(FL, FR) is, by default, white noise ``w`` (``DesignWeights.preview_std`` per sample, left and
right correlated by ``DesignWeights.road_lr_corr``): the same sample drives the front tyres and
enters the delay line, ``d_1+ = w``; no noise of its own on the rear road. Optionally
(``DesignWeights.preview_corr_s > 0``) it is a first-order Gauss-Markov state ``r`` instead,
``r+ = alpha r + w``, ``d_1+ = r``; that makes the regulator extrapolate the front road.

The rear road is then a *state*, not noise: the Kalman filter on the augmented model estimates
the front road from the IMU and, because the delay line is part of the state, keeps refining the
stored values (a fixed-lag smoother for free), so the filter knows the road the rear wheels are
on; the LQR on the augmented model is the classic preview LQR (the gain on the delay line is the
feed-forward of the road the rear will meet). Its default weights are
:data:`controller.weights.PREVIEW_WEIGHTS`; designed with them, it is road-adaptive like the
default LQG (:func:`adaptive_preview_lqg`: a rough-road gain on the same observer, found on the
ISO C design road at the design speed; measured in docs/control.md).

The runtime is the plain :class:`controller.design.Lqg` with the augmented matrices; per tick it
is one (n_aug x n_aug) matrix-vector product (n_aug = 14 + 2 (N + 1), 148 at 500 Hz and
20 m/s for the sedan).

Written by hand: the augmentation only; Riccati solutions are python-control's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from controller.design import DesignModel, DesignWeights, Lqg
from controller.kalman import design_kalman
from controller.lqr import LqrGain, dlqr_gain, output_cost

FloatArray = NDArray[np.float64]


def preview_model(model: DesignModel, speed: float, corr_s: float = 0.0) -> DesignModel:
    """The design model augmented with the wheelbase delay line (and a front road state).

    Parameters
    ----------
    model : DesignModel
        Physical (grey-box) design model; road inputs ordered FL FR RL RR, no road
        feed-through to the IMU outputs (``Dq = 0``, true of the physical model).
    speed : float
        Vehicle speed, m/s (> 0).
    corr_s : float
        0 (default): the front road velocity is white noise ``w`` (2), which drives the front
        tyres and the delay line's first slot; states ``[x (n), d_1 .. d_{N+1} (2 each)]``.
        > 0: a Gauss-Markov front road state ``r`` of this correlation time, s, driven by
        ``w``; states ``[x (n), r (2), d_1 .. d_{N+1}]``.

    Returns
    -------
    DesignModel
        ``Bq`` (n_aug, 2) is where ``w`` enters; ``Dq`` is zero; ``Cz`` padded.
    """
    if not speed > 0:
        raise ValueError(f"preview speed={speed!r}: expected a speed > 0 m/s")
    if not corr_s >= 0:
        raise ValueError(f"preview correlation time={corr_s!r}: expected >= 0 s")
    if np.any(model.Dq != 0):
        raise ValueError("preview: the design model's outputs feel the road directly (Dq != 0)")
    dt = model.dt
    lag = model.wheelbase / speed / dt
    N = int(np.floor(lag))
    f = lag - N
    if N < 1:
        raise ValueError(f"wheelbase delay {lag:.2f} samples at {speed} m/s: expected >= 1")
    n = model.n_states
    nr = 2 if corr_s > 0 else 0
    na = n + nr + 2 * (N + 1)

    def dslot(j: int) -> slice:  # d_j, j = 1..N+1
        return slice(n + nr + 2 * (j - 1), n + nr + 2 * j)

    A = np.zeros((na, na))
    rear = np.zeros((2, na))  # rear road velocity as a function of the state
    rear[:, dslot(N)] = (1.0 - f) * np.eye(2)
    rear[:, dslot(N + 1)] = f * np.eye(2)
    A[:n, :n] = model.A
    A[:n] += model.Bq[:, 2:] @ rear
    for j in range(1, N + 1):
        A[dslot(j + 1), dslot(j)] = np.eye(2)
    Bw = np.zeros((na, 2))
    if corr_s > 0:
        ir = slice(n, n + 2)
        A[:n, ir] = model.Bq[:, :2]
        A[ir, ir] = np.exp(-dt / corr_s) * np.eye(2)
        A[dslot(1), ir] = np.eye(2)
        Bw[ir] = np.eye(2)
    else:  # the same white sample drives the front tyres now and enters the delay line
        Bw[:n] = model.Bq[:, :2]
        Bw[dslot(1)] = np.eye(2)
    C = np.zeros((model.C.shape[0], na))
    C[:, :n] = model.C
    Bf = np.zeros((na, 4))
    Bf[:n] = model.Bf
    Cz = np.zeros((model.Cz.shape[0], na))
    Cz[:, :n] = model.Cz
    return replace(model, A=A, Bq=Bw, Bf=Bf, C=C, Dq=np.zeros((C.shape[0], 2)), Cz=Cz)


def build_preview_lqg(model: DesignModel, noise_var: FloatArray, W: FloatArray, Rf: FloatArray,
                      weights: DesignWeights, force_limit: float, speed: float
                      ) -> tuple[Lqg, LqrGain]:
    """The preview LQG for output weights ``W`` and force weights ``Rf`` on ``model``.

    Observer process noise: the front road velocity, std ``weights.preview_std`` per sample
    (left and right correlated ``weights.road_lr_corr``; no noise of its own on the rear road,
    which is the delay line's). With a Gauss-Markov front road state
    (``weights.preview_corr_s > 0``) a white road-velocity noise on the front inputs of the
    vehicle states (``weights.road_std``) is added for what that model misses.
    """
    aug = preview_model(model, speed, weights.preview_corr_s)
    n = model.n_states
    Q, R, N = output_cost(aug.Cz, aug.Dz, W, Rf)
    gain = dlqr_gain(aug.A, aug.Bf, Q, R, N)
    if weights.preview_corr_s > 0:
        white = np.zeros((aug.n_states, 2))
        white[:n] = model.Bq[:, :2]
        Bw = np.hstack([aug.Bq, white])
        std = np.array([weights.preview_std] * 2 + [weights.road_std] * 2)
    else:
        Bw, std = aug.Bq, np.full(2, weights.preview_std)
    cov = np.diag(std**2)
    c = weights.road_lr_corr  # the front road's left/right correlation (the white sample)
    cov[0, 1] = cov[1, 0] = c * std[0] * std[1]
    kf = design_kalman(aug.A, aug.Bf, Bw, aug.C, model.Df, cov,
                       np.asarray(noise_var, dtype=float), state_noise=weights.state_noise)
    H = R + aug.Bf.T @ gain.S @ aug.Bf
    return Lqg(kf=kf, K=gain.K, force_limit=force_limit, H=0.5 * (H + H.T)), gain


def adaptive_preview_lqg(model: DesignModel, noise_var: FloatArray, smooth: Lqg,
                         smooth_weights: DesignWeights, force_limit: float, speed: float,
                         rate_step: float | None, design_road: FloatArray
                         ) -> tuple[Lqg, DesignWeights, tuple[float, float] | None, int]:
    """The road-adaptive preview LQG: ``smooth`` (the bumpy-road preview gain) and a rough-road
    preview gain on the same observer, blended by the road's roughness
    (:class:`controller.runtime.RoadAdaptive`), as the default LQG does.

    The rough gain's weights come from the minimax of the ISO C design road's rows over
    passive, at the design ``speed`` (the delay line's), on the model's 15-state twin
    (:func:`controller.minimax.minimax_weights`, observer held). Returns the LQG, the rough
    weights, the detector's levels (None: the rough gain alone, the detector cannot tell the
    roads apart) and the designs spent.
    """
    from controller.design import _weights_vectors
    from controller.design_loop import roughness_levels
    from controller.minimax import ROUGH_EVALUATIONS, minimax_weights, rough_start
    from controller.runtime import RoadAdaptive

    aug = preview_model(model, speed, smooth_weights.preview_corr_s)

    def build(w: DesignWeights) -> Lqg:  # the smooth gain's observer: only the regulator
        Q, R, N = output_cost(aug.Cz, aug.Dz, *_weights_vectors(model, w))
        gain = dlqr_gain(aug.A, aug.Bf, Q, R, N)
        H = R + aug.Bf.T @ gain.S @ aug.Bf
        return Lqg(kf=smooth.kf, K=gain.K, force_limit=force_limit, H=0.5 * (H + H.T),
                   rate_step=rate_step)

    found = minimax_weights(model, noise_var, build, rough_start(smooth_weights),
                            ROUGH_EVALUATIONS, design_road, iso_margin=None, observer=False,
                            road="iso-C", iso_speed=speed)
    rough = build(found.weights)
    smooth.rate_step = rate_step
    levels = roughness_levels(model, smooth, rough, noise_var, design_road, speed)
    lqg = rough if levels is None else Lqg(
        kf=smooth.kf, K=smooth.K, force_limit=force_limit, H=smooth.H, rate_step=rate_step,
        rough=RoadAdaptive(rough.K, rough.H, levels, 1.0 / model.dt))
    return lqg, found.weights, levels, found.evaluations


def preview_builder(speed: float) -> Callable[..., tuple[Lqg, LqrGain]]:
    """A :data:`controller.design.Builder` for :func:`controller.design.design_lqg`."""
    def build(model: DesignModel, noise_var: FloatArray, W: FloatArray, Rf: FloatArray,
              weights: DesignWeights, force_limit: float) -> tuple[Lqg, LqrGain]:
        return build_preview_lqg(model, noise_var, W, Rf, weights, force_limit, speed)

    return build
