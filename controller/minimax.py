"""The LQG weight search: a minimax on the controller's own design model, never the truth.

:func:`minimax_weights` scores a weight set by one of two objectives, on the car's 15-state twin
(:attr:`controller.design.DesignModel.full`) with the force limit and the IMU noise's share
(:mod:`controller.design_loop`):

* ``road="bumpy"``: the largest of the 7 RMS rows (heave at the IMU, pitch, roll, tyre loads
  1-4) as active / passive over the paper's ratio (:func:`fullcar.paper.paper_row_ratios`) on
  the bumpy design road; optionally no ISO C design-road row above ``iso_margin`` x passive;
* ``road="iso-C"``: the largest ISO C design-road row over passive (a rough-road gain).

For each point the deflection weight is fitted (secant steps in its log, warm-started) so that
the bumpy design road's peak_mu is in :data:`PEAK_MU_BAND` (ISO C objective: at most its top).
The outer search is scipy's Nelder-Mead over the logs of the pitch and roll acceleration
weights, the tyre-load weight and its rear ratio, the force weight and (optionally) the
observer's road std and left/right road correlation, with a fixed budget; it uses no random
number, so a model gives the same weights every time. The default design of
:func:`controller.design.design_lqg` runs it twice (smooth and rough gain). Written by hand:
the score and the constraint handling; the optimiser and the Riccati solutions are scipy's and
python-control's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from controller.design_loop import (
    ISO_SPEED,
    closed_loop,
    force_step_variance,
    iso_variance,
    noise_variance,
    passive_rows,
    simulate_loop,
)
from controller.design_road import bumpy_road
from controller.weights import TUNED_WEIGHTS, DesignWeights
from fullcar.paper import paper_row_ratios

if TYPE_CHECKING:
    from controller.design import DesignModel

FloatArray = NDArray[np.float64]

#: No ISO C design-road row may exceed this fraction of passive (the margin covers the
#: difference between the design model and the car, and one 10 s road against the expectation).
ISO_MARGIN = 0.95
#: Designs the rough-road gain's search may spend.
ROUGH_EVALUATIONS = 30
#: The rattle space to use on the bumpy design road: peak_mu within these bounds.
PEAK_MU_BAND = (0.8, 0.9)
#: Designs the outer search may spend (each costs one or a few LQG designs).
MAX_EVALUATIONS = 36
#: Penalty per unit of ISO C excess over :data:`ISO_MARGIN`, in units of the score.
ISO_PENALTY = 20.0


@dataclass(frozen=True)
class MinimaxResult:
    """What the search found.

    Attributes
    ----------
    weights : DesignWeights
        The best weight set (its ``mu`` the deflection weight that meets the peak_mu band).
    score : float
        Its objective: the worst bumpy row over the paper's ratio (7 rows), or for the
        ISO C objective its worst ISO C row over passive.
    bumpy, iso : ndarray, shape (7,)
        Its rows as active / passive on the two design roads.
    peak_mu : float
        Its bumpy design-road peak relative deflection.
    evaluations : int
        LQG designs spent.
    """

    weights: DesignWeights
    score: float
    bumpy: FloatArray
    iso: FloatArray
    peak_mu: float
    evaluations: int

class MinimaxSearch:
    """The search's state: the design model, the roads, the passive rows, the warm start.

    ``build(weights) -> Lqg`` designs one LQG for a weight set (the caller's builder, so the
    search designs exactly what the controller runs).
    """

    def __init__(self, model: DesignModel, noise_var: FloatArray, build: object,
                 design_road: FloatArray | None = None,
                 iso_margin: float | None = ISO_MARGIN, road: str = "bumpy",
                 iso_speed: float = ISO_SPEED) -> None:
        if road not in ("bumpy", "iso-C"):
            raise ValueError(f"minimax road {road!r}: expected 'bumpy' or 'iso-C'")
        self.model, self.build = model, build
        self.iso_margin, self.road, self.iso_speed = iso_margin, road, iso_speed
        self.noise_var = np.asarray(noise_var, dtype=float)
        self.q = (bumpy_road(1.0 / model.dt, model.wheelbase) if design_road is None
                  else np.asarray(design_road, dtype=float))
        self.car = model.full or model
        self.passive_bumpy, self.passive_iso = passive_rows(self.car, self.q, iso_speed)
        self.paper = paper_row_ratios("bumpy")
        self.evaluations = 0
        self._log_mu = float(np.log(TUNED_WEIGHTS.mu))
        self.best: MinimaxResult | None = None
        self._best_score = float("inf")

    def rows(self, w: DesignWeights) -> tuple[FloatArray, FloatArray, float, float]:
        """Bumpy and ISO C rows (active / passive, (7,) each), bumpy peak_mu, and the ISO C
        design road's force slew (with the ISO C objective and a rate limit: three standard
        deviations of the largest force change per tick over the rate step; else 0).

        The roads drive the car's 15-state twin (:attr:`DesignModel.full`, when the model has
        one): the road's warp loads the tyres although the design model leaves it out."""
        self.evaluations += 1
        try:
            lqg = self.build(w)  # type: ignore[operator]
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            inf = np.full(7, np.inf)  # no stabilising Riccati solution for these weights
            return inf, inf, float("inf"), float("inf")
        m, car = self.model, self.car
        loop = closed_loop(m, lqg)
        if np.max(np.abs(np.linalg.eigvals(loop.A))) >= 1.0:
            inf = np.full(7, np.inf)
            return inf, inf, float("inf"), float("inf")
        nv = noise_variance(loop, self.noise_var)
        road = closed_loop(car, lqg)
        xs = simulate_loop(road, lqg, self.q)
        r = xs @ road.Cr.T + self.q @ road.Dr.T
        bumpy = np.sqrt(np.mean(r**2, axis=0) + nv) / self.passive_bumpy
        iso = np.sqrt(iso_variance(road.A, road.Bq, road.Cr, road.Dr, m.dt, m.wheelbase,
                                   speed=self.iso_speed) + nv) / self.passive_iso
        mu = car.index("mu")
        defl = xs[:, :car.n_states] @ car.Cz[mu].T + xs[:, -4:] @ car.Dz[mu].T
        peak_mu = float(np.max(np.abs(defl)))
        slew = 0.0
        if self.road == "iso-C" and lqg.rate_step is not None:
            var = force_step_variance(road, loop, self.noise_var, m.dt, m.wheelbase,
                                      self.iso_speed)
            slew = 3.0 * float(np.sqrt(np.max(var))) / lqg.rate_step
        return bumpy, iso, peak_mu, slew

    def fit_rattle(self, w: DesignWeights) -> tuple[DesignWeights, FloatArray, FloatArray,
                                                    float, float]:
        """``w`` with the deflection weight that puts peak_mu in :data:`PEAK_MU_BAND`.

        Secant steps on ``log mu_weight`` against ``log peak_mu`` from the last point found
        (at most 4 designs); if the band is not reached, the feasible point nearest it. With
        the ISO C objective only the upper bound holds (a rough-road gain need not use the
        rattle space on the bumpy road, only respect it)."""
        lo, hi = PEAK_MU_BAND if self.road == "bumpy" else (0.0, PEAK_MU_BAND[1])
        target = np.log(lo + 0.7 * (hi - lo))  # near the top: the rattle space is for use
        tried: list[tuple[float, DesignWeights, FloatArray, FloatArray, float, float]] = []
        log_mu, slope = self._log_mu, -0.5  # peak_mu falls as the weight rises
        for _ in range(4):
            trial = replace(w, mu=float(np.exp(log_mu)))
            bumpy, iso, peak, slew = self.rows(trial)
            tried.append((log_mu, trial, bumpy, iso, peak, slew))
            if lo <= peak <= hi or not np.isfinite(peak):
                break
            if len(tried) >= 2:
                (l0, *_, p0, _), (l1, *_, p1, _) = tried[-2], tried[-1]
                if p1 != p0 and l1 != l0:
                    slope = min(-0.05, (np.log(p1) - np.log(p0)) / (l1 - l0))
            log_mu = float(np.clip(log_mu + (np.log(peak) - target) / -slope, log_mu - 4.0,
                                   log_mu + 4.0))
        feasible = [t for t in tried if t[4] <= hi]
        pick = (max(feasible, key=lambda t: t[4]) if feasible
                else min(tried, key=lambda t: t[4]))
        self._log_mu = pick[0]
        return pick[1], pick[2], pick[3], pick[4], pick[5]

    def objective(self, bumpy: FloatArray, iso: FloatArray) -> float:
        """Bumpy: the worst row over the paper's; ISO C: the worst row over passive."""
        return float(np.max(bumpy / self.paper) if self.road == "bumpy" else np.max(iso))

    def score(self, bumpy: FloatArray, iso: FloatArray, peak_mu: float,
              slew: float = 0.0) -> float:
        """:meth:`objective` plus the penalties of the constraints (ISO C margin, peak_mu, and
        a force slew over 1: a rough-road gain the actuators' rate limit would clip)."""
        if not (np.all(np.isfinite(bumpy)) and np.all(np.isfinite(iso))):
            return float("inf")
        s = self.objective(bumpy, iso)
        if self.iso_margin is not None:
            s += ISO_PENALTY * max(0.0, float(np.max(iso)) - self.iso_margin)
        s += ISO_PENALTY * max(0.0, peak_mu - PEAK_MU_BAND[1])
        s += ISO_PENALTY * max(0.0, slew - 1.0)
        return s

    def evaluate(self, w: DesignWeights) -> float:
        """Fit the rattle weight for ``w``, score it, keep the best."""
        w, bumpy, iso, peak, slew = self.fit_rattle(w)
        s = self.score(bumpy, iso, peak, slew)
        if self.best is None or s < self._best_score:
            self._best_score = s
            self.best = MinimaxResult(w, self.objective(bumpy, iso), bumpy, iso, peak,
                                      self.evaluations)
        return s


#: The searched weights: pitch and roll acceleration, tyre load, its rear ratio, force.
#: Observer: road std (log) and left/right road correlation (as 1 - corr, log).
_FIELDS = ("acc_pitch", "acc_roll", "eta", "eta_rear_ratio", "force", "road_std",
           "road_lr_uncorr")


def _coordinates(w: DesignWeights) -> FloatArray:
    return np.log([w.acc[1], w.acc[2], w.eta, w.eta_rear_ratio, w.force, w.road_std,
                   max(1.0 - w.road_lr_corr, 0.05)])


def _weights_at(base: DesignWeights, u: FloatArray) -> DesignWeights:
    v = np.exp(u)
    return replace(base, acc=(base.acc[0], float(v[0]), float(v[1])), eta=float(v[2]),
                   eta_rear_ratio=float(v[3]), force=float(v[4]), road_std=float(v[5]),
                   road_lr_corr=float(np.clip(1.0 - v[6], 0.0, 0.95)))


def minimax_weights(model: DesignModel, noise_var: FloatArray, build: object,
                    start: DesignWeights = TUNED_WEIGHTS,
                    max_evaluations: int = MAX_EVALUATIONS,
                    design_road: FloatArray | None = None,
                    iso_margin: float | None = ISO_MARGIN, observer: bool = True,
                    road: str = "bumpy", iso_speed: float = ISO_SPEED) -> MinimaxResult:
    """Search the weights of the plain LQG for the minimax score on ``model``.

    Parameters
    ----------
    model : DesignModel
        The grey-box design model (physical tyre-load and deflection outputs).
    noise_var : ndarray, shape (3,)
        Calibrated IMU noise variance ``[az (m/s^2)^2, q, p (rad/s)^2]``.
    build : callable
        ``build(weights) -> Lqg``: one LQG design for a weight set (its force and rate limits
        are the ones the design-road closed loop respects).
    start : DesignWeights
        The first point (its other fields are kept).
    max_evaluations : int
        Budget of outer points (each costs one to four designs).
    design_road : ndarray (n, 4), optional
        Bumpy design road velocities, m/s (default :func:`controller.design_road.bumpy_road`).
    iso_margin : float or None
        Largest ISO C design-road row as a fraction of passive; None: no ISO constraint.
    observer : bool
        Search the observer's road model too (road std, left/right correlation); False:
        keep ``start``'s.
    road : {"bumpy", "iso-C"}
        The objective: the worst bumpy row over the paper's, or the worst ISO C row over
        passive (a rough-road gain).
    iso_speed : float
        The ISO C design road's speed, m/s (a preview LQG's: its design speed).
    """
    if not model.index("mu") or not model.index("eta"):
        raise ValueError("minimax_weights: expected a grey-box model (eta and mu outputs)")
    search = MinimaxSearch(model, noise_var, build, design_road, iso_margin, road, iso_speed)
    full = _coordinates(start)
    dims = len(_FIELDS) if observer else len(_FIELDS) - 2
    u0 = full[:dims]
    step = np.full(len(_FIELDS), np.log(3.0))
    step[-1] = np.log(0.2)  # first try: left/right correlation 0.8
    simplex = np.vstack([u0, u0 + np.diag(step[:dims])])

    def at(u: FloatArray) -> DesignWeights:
        return _weights_at(start, np.concatenate([u, full[dims:]]))

    scipy.optimize.minimize(lambda u: search.evaluate(at(u)), u0,
                            method="Nelder-Mead",
                            options={"maxfev": max_evaluations, "initial_simplex": simplex,
                                     "xatol": 0.05, "fatol": 1e-3})
    assert search.best is not None
    return replace(search.best, evaluations=search.evaluations)

def rough_start(smooth: DesignWeights) -> DesignWeights:
    """Where the rough-road gain's search starts from the smooth-road weights: ten times the
    tyre-load weight on every corner, equal acceleration weights (a rough road is a tyre-load
    problem first), the same observer."""
    return replace(smooth, eta=10.0 * smooth.eta, eta_rear_ratio=1.0, acc=(1.0, 1.0, 1.0))
