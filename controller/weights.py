"""The LQG design weights (:class:`DesignWeights`) and the default set of the bench.

Used by :mod:`controller.design` (the weight search) and :mod:`controller.preview`; the study
that chose the defaults is ``bench_suite.control_study`` (docs/control.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Road-velocity standard deviation per sample the observer assumes, m/s (see docs/control.md).
ROAD_VELOCITY_STD = 0.3


@dataclass(frozen=True)
class DesignWeights:
    """LQR weights (cost per unit of each normalised performance output squared).

    Attributes
    ----------
    acc : (float, float, float)
        Heave (m/s^2), pitch and roll (rad/s^2) acceleration weights.
    eta : float
        Relative tyre-load weight (each wheel).
    mu : float
        Relative deflection weight (each corner); the search's starting value.
    force : float
        Force weight per (kN)^2.
    target_peak_mu : float
        The search raises ``mu`` until the design bumpy road's peak_mu is at most this.
    road_std : float
        Road velocity std per sample assumed by the observer, m/s.
    state_noise : float
        Relative extra process noise on every state (robustness).
    eta_rear_ratio, mu_rear_ratio, road_std_rear_ratio : float
        Rear-axle tyre-load weight, deflection weight and observer road std relative to the
        front's (1: the same on every corner).
    blackbox_target_peak_mu : float
        Black-box route: the force weight is raised until the *estimated* design-road peak_mu
        (:func:`blackbox_deflection_estimate`) is at most this (the estimate is approximate,
        hence a lower target than the grey-box route's).
    preview_std : float
        Preview LQG: std per sample of the front road velocity the observer assumes (white, or
        the driving noise of a Gauss-Markov state), m/s (:mod:`controller.preview`).
    preview_corr_s : float
        Preview LQG: correlation time of a Gauss-Markov front road-velocity state, s; 0: the
        front road velocity is white noise (no road state).
    road_corr_s : float
        Plain LQG: correlation time of a Gauss-Markov road-velocity state per corner in the
        design model (:func:`controller.design_model.road_state_model`), s; 0: none (the road
        velocity is white process noise only).
    road_gm_std : float
        Std per sample of that state's driving noise, m/s.
    road_lr_corr : float
        Observer: correlation of the road velocity between the left and the right wheel of an
        axle, in [0, 1) (real tracks are correlated; 0: independent corners). Less left/right
        difference in the noise model means a smoother roll estimate.
    """

    acc: tuple[float, float, float] = (1.0, 1.0, 4.0)
    eta: float = 2.0
    mu: float = 0.05
    force: float = 1e-2
    target_peak_mu: float = 0.9
    road_std: float = ROAD_VELOCITY_STD
    state_noise: float = 0.0
    eta_rear_ratio: float = 1.0
    mu_rear_ratio: float = 1.0
    road_std_rear_ratio: float = 1.0
    blackbox_target_peak_mu: float = 0.85
    preview_std: float = 0.3
    preview_corr_s: float = 0.0
    road_corr_s: float = 0.0
    road_gm_std: float = 0.0
    road_lr_corr: float = 0.0

    def road_std_vector(self) -> FloatArray:
        """Observer road-velocity std per corner (FL FR RL RR), m/s."""
        r = self.road_std_rear_ratio
        return self.road_std * np.array([1.0, 1.0, r, r])


#: The default design (see :func:`default_weights` and docs/control.md). The weights are the
#: earlier defaults; what changed is the saturation (the H-metric projection of :class:`Lqg`).
TUNED_WEIGHTS = DesignWeights()


#: The preview LQG's default (:func:`default_weights` with ``preview=True``): the front road
#: velocity white in the observer (left and right correlated 0.93, no road state, no noise of
#: its own on the rear road: the delay line carries it), and its weights searched on the
#: identified sedan (bumpy road, realistic IMU, 5 kN, seeds 0-3) for the worst row over the
#: paper's with no row more than ~10 % above the default LQG's.
PREVIEW_WEIGHTS = DesignWeights(acc=(1.47, 0.861, 5.19), eta=1.31, eta_rear_ratio=2.03,
                                mu=0.0584, mu_rear_ratio=2.38, force=2.7e-3, preview_std=0.303,
                                preview_corr_s=0.0, road_lr_corr=0.93)


def default_weights(noise_var: FloatArray, preview: bool = False) -> DesignWeights:
    """Default design weights for the calibrated IMU noise variance ``[az, q, p]`` (3,).

    The controller knows its sensor's noise from the calibration, so it may pick its weights
    from it (the truth is never used). The same set serves both noise profiles of the bench
    (``realistic`` and ``paper``): no noise-dependent set found in the study
    (``bench_suite.control_study``, docs/control.md) beat it on the real plant with the 5 kN
    limit; the deflection-weight search adapts it to each car's rattle space. ``preview``:
    the wheelbase-preview LQG's set, :data:`PREVIEW_WEIGHTS`.
    """
    del noise_var
    return PREVIEW_WEIGHTS if preview else TUNED_WEIGHTS
