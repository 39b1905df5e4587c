"""The look-ahead controller: preview LQG fed by the road sensor ahead of the front wheels.

A :class:`controller.api.Controller` (``--controller lookahead``). It identifies the vehicle like
the LQG (:class:`controller.lqg_controller.LqgController`: campaign, grey-box fit; or a saved
model), designs the look-ahead law on the identified model
(:func:`controller.lookahead_design.design_lookahead`) and, in closed loop, takes the sensor's
samples through the optional :meth:`LookaheadController.on_lookahead` (``LOOKAHEAD`` frames on a
bus): the road height ahead of the front-left and front-right wheel, the speed and the distance
ahead that height is for. :class:`RoadPreview` files each height at the tick the front wheel
will be over it (``k + distance / (speed dt)``), holds the last height over a dropout, and turns
the heights into road velocities by a Gaussian-smoothed difference (the sensor's noise, a few
mm, would otherwise be amplified by ``1 / dt``); the rear wheels get the front tracks one
wheelbase / speed later. From the heights it also tells a smooth road from a rough one
(:class:`RoadPreview`) and runs the design's smooth-road or rough-road regulator and observer.
A sequence with no look-ahead sample by tick 1 runs the plain LQG.

Per tick: a 14-state Kalman update with the road velocity as a known input, the feedback, and
the feed-forward over the horizon (``4 x 4J`` products, J = 500 at 500 Hz).
Written by hand: the buffer and the glue.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from bridge.protocol import LOOKAHEAD_HEIGHT_INVALID, LOOKAHEAD_HEIGHT_STEP
from controller.api import Command, ControllerSetup, FloatArray
from controller.design import box_project
from controller.design_model import DesignModel, physical_design_model
from controller.lookahead_design import (
    LookaheadDesign,
    LookaheadWeights,
    design_lookahead,
    lqg_and_lookahead,
)
from controller.lqg_controller import LqgController
from controller.model_file import load_model_file

_ZERO4 = np.zeros(4)


@dataclass(frozen=True)
class LookaheadSample:
    """One look-ahead sensor sample (what a ``LOOKAHEAD`` frame says).

    Attributes
    ----------
    heights : ndarray, shape (2,)
        Road height ahead of the front-left and front-right wheel, m (NaN: no valid height).
    speed_mps : float
        Vehicle speed, m/s.
    distance_m : float
        How far ahead of the front wheels these heights are now, m (latency accounted).
    """

    heights: FloatArray
    speed_mps: float
    distance_m: float


def sample_from_frame(sig: dict[str, float]) -> LookaheadSample:
    """The sample a decoded ``LOOKAHEAD`` frame carries (a height at the raw minimum: NaN)."""
    h = np.array([sig["HeightL"], sig["HeightR"]], dtype=float)
    h[h <= LOOKAHEAD_HEIGHT_INVALID + 0.5 * LOOKAHEAD_HEIGHT_STEP] = np.nan
    return LookaheadSample(h, float(sig["Speed"]), float(sig["Distance"]))


def sample_tick(last_k: int, seq: int) -> int:
    """The tick of a frame with ``Seq = seq`` (mod 256) at or before the tick ``last_k``."""
    return last_k - ((last_k - seq) & 0xFF)


#: Below this much preview of final (fully smoothed) velocities the provisional ones (the
#: heights past the last sample held) are used too, s.
MIN_FINAL_PREVIEW_S = 0.2
#: Road-class threshold, m^2: the height variance between the two smoothing scales above which
#: the road ahead is rough (white sensor noise adds about as much to both residuals).
ROUGH_VARIANCE = 1e-6
#: The two smoothing scales of that test, s (well above the bumpy road's 1 Hz, below ISO C's
#: short waves).
CLASSIFY_S = (0.01, 0.03)


def _gauss(s: float, m: int) -> FloatArray:
    g = np.exp(-0.5 * (np.arange(-m, m + 1) / max(s, 0.5)) ** 2)
    return np.asarray(g / g.sum(), dtype=float)


class RoadPreview:
    """Front-track heights by the tick the front wheels reach them; smoothed road velocities.

    Two smoothings of the heights (Gaussian, standard deviations ``smooth_s`` and
    ``rough_smooth_s``); which one gives the velocities depends on the road ahead: *rough*
    when the heights' variance between two scales :data:`CLASSIFY_S` (the residual after the
    wider smoothing less the residual after the narrower one, over the last 1 s of samples,
    less the white sensor noise's share, estimated from the residual of a one-sample
    smoothing) exceeds :data:`ROUGH_VARIANCE`; the coarse approach profile of tick 0 is left
    out, so a road test starts smooth. A smooth road (the bumpy road's 20 m waves) keeps the wide
    smoothing, which removes most of the sensor's noise; a rough one (ISO C) needs the narrow
    one, or the filter is fed a road without its short waves.

    Parameters
    ----------
    dt : float
        Tick, s.
    wheelbase : float
        a + b, m (the rear wheels' delay).
    smooth_s, rough_smooth_s : float
        Standard deviations of the two Gaussian smoothings of the heights, s.
    """

    def __init__(self, dt: float, wheelbase: float, smooth_s: float = 0.06,
                 rough_smooth_s: float = 0.02) -> None:
        self.dt, self.wheelbase = dt, wheelbase
        self._s = (smooth_s / dt, rough_smooth_s / dt)
        m = math.ceil(3 * max(max(self._s), 0.5))
        self._m = m
        kers = []
        for sc in self._s:
            g = _gauss(sc, m)
            kers.append((np.concatenate([[0.0], g]) - np.concatenate([g, [0.0]])) / dt)
        self._dker = np.array(kers)  # V[t, c] = dker[c] . Z[t-m : t+m+2]
        self._dker_T = np.ascontiguousarray(self._dker.T)
        self.reset()

    def reset(self) -> None:
        """A new sequence: the road ahead unknown (flat at rest height), smooth."""
        self._pad = self._m + 2
        self.Z = np.zeros((4096, 2))
        self.V = np.zeros((4096, 2, 2))  # tick, smoothing (0 wide, 1 narrow), side
        self.known = -1  # last tick with a height
        self.final = -1  # last tick with a velocity
        self.speed = 0.0
        self._last = np.zeros(2)
        self.samples = 0
        self.rough = False
        self._classified = -1
        self._dense_from: int | None = None  # first tick of the per-tick samples

    def _grow(self, need: int) -> None:
        while need >= self.Z.shape[0]:
            self.Z = np.vstack([self.Z, np.zeros_like(self.Z)])
            self.V = np.vstack([self.V, np.zeros_like(self.V)])

    def add(self, k: int, sample: LookaheadSample) -> None:
        """File the sample that came with tick ``k``."""
        if not (sample.speed_mps > 0 and sample.distance_m >= 0):
            return
        self.speed = float(sample.speed_mps)
        h = np.where(np.isfinite(sample.heights), sample.heights, self._last)
        t = k + round(sample.distance_m / (self.speed * self.dt))
        if t <= self.known:
            return
        p = self._pad
        self._grow(t + p + self._m + 2)
        lo = self.known + 1
        if lo < t:  # a gap (dropped frames): interpolate from the last height
            f = (np.arange(lo, t) - self.known)[:, None] / (t - self.known)
            self.Z[lo + p:t + p] = self._last + f * (h - self._last)
        self.Z[t + p] = h
        self.Z[t + p + 1:] = h  # held beyond the last sample
        self._last = h
        self.known = t
        self.samples += 1
        if k > 0 and self._dense_from is None:  # the approach profile (tick 0) is coarse
            self._dense_from = t
        # velocities up to t - 1; the last m are provisional (the heights past t held) and
        # recomputed as samples come, so a short look-ahead still has its preview
        m = self._m
        lo_v = max(self.final - m, 0)
        win = sliding_window_view(self.Z[lo_v + p - m:t + p + m + 1], 2 * m + 2, axis=0)
        self.V[lo_v + p:t + p] = (win @ self._dker_T).transpose(0, 2, 1)
        self.final = t - 1
        if self.known - self._classified >= 50:
            self._classify()

    def _classify(self) -> None:
        p = self._pad
        n = round(1.0 / self.dt)
        if self._dense_from is None:
            return
        z = self.Z[max(self._dense_from, self.known - n) + p:self.known + p + 1]
        scales = (0.7, CLASSIFY_S[0] / self.dt, CLASSIFY_S[1] / self.dt)
        m = math.ceil(3 * scales[2])
        if z.shape[0] < 4 * m:
            return
        res, white = [], []
        for sc in scales:
            g = _gauss(sc, m)
            sm = np.column_stack([np.convolve(z[:, i], g, mode="valid") for i in (0, 1)])
            res.append(float(np.mean((z[m:-m] - sm) ** 2)))
            white.append(1.0 - 2.0 * g[m] + float(g @ g))  # white noise's share in that residual
        noise = res[0] / white[0]  # the sensor's noise variance, from the finest residual
        self.rough = res[2] - res[1] - (white[2] - white[1]) * noise > ROUGH_VARIANCE
        self._classified = self.known

    def velocities(self, k: int, J: int) -> FloatArray:
        """Road velocities FL FR RL RR over ticks ``k .. k+J-1``, (J, 4) m/s (0 where unknown)."""
        p = self._pad
        c = int(self.rough)
        self._grow(k + J + p + 2)
        out = np.zeros((J, 4))
        last = self.final - self._m  # the last final velocity
        if last - k < round(MIN_FINAL_PREVIEW_S / self.dt):  # a short look-ahead: provisional too
            last = self.final
        n_front = max(0, min(J, last - k + 1))
        if n_front:
            out[:n_front, :2] = self.V[k + p:k + p + n_front, c]
        if self.speed > 0:
            lag = self.wheelbase / (self.speed * self.dt)
            N = int(lag)
            f = lag - N
            start = k - N
            n_rear = max(0, min(J, last - start + 1))
            if n_rear and start - 1 + p >= 0:
                a = self.V[start + p:start + p + n_rear, c]
                b = self.V[start - 1 + p:start - 1 + p + n_rear, c]
                out[:n_rear, 2:] = (1.0 - f) * a + f * b
        return out


class LookaheadLqg:
    """Runtime of one :class:`LookaheadDesign`: observer, feedback, feed-forward, saturation.

    Parameters
    ----------
    design : LookaheadDesign
    force_limit : float
        N.
    preview : RoadPreview
    """

    def __init__(self, design: LookaheadDesign, force_limit: float, preview: RoadPreview) -> None:
        self.d, self.force_limit, self.preview = design, force_limit, preview
        self.J = design.Kff.shape[0]
        self._laws = [(K, np.ascontiguousarray(Kff.transpose(1, 0, 2).reshape(4, -1)), H)
                      for K, Kff, H in ((design.K, design.Kff, design.H), design.rough)]
        self._gains = [(np.eye(kf.n_states) - kf.M @ kf.C, kf.M, kf.M @ kf.Df)
                       for kf in (design.kf, design.kf_rough)]
        self.reset()

    def reset(self) -> None:
        self.x_prior = np.zeros(self.d.kf.n_states)

    def _predict(self, k: int, x_post: FloatArray, F: FloatArray) -> None:
        kf = self.d.kf
        w = self.preview.velocities(k, 1)[0]
        self.x_prior = kf.A @ x_post + kf.Bf @ F + self.d.Bq @ w

    def on_measurement(self, k: int, y: FloatArray, F: FloatArray) -> FloatArray:
        """Sample ``y_k`` (bias removed, (3,)) with ``F_k`` acting; returns ``F_k+1``, N."""
        I_MC, M, MDf = self._gains[int(self.preview.rough)]
        x_post = I_MC @ self.x_prior + M @ y - MDf @ F
        self._predict(k, x_post, F)
        return self.command(k + 1)

    def on_missing(self, k: int, F: FloatArray) -> None:
        """No sample at tick ``k``: time update only."""
        self._predict(k, self.x_prior, F)

    def command(self, k: int) -> FloatArray:
        """The force for tick ``k`` from the predicted state and the road ahead, N (4,)."""
        W = self.preview.velocities(k, self.J)
        K, Kff, H = self._laws[int(self.preview.rough)]
        F = -K @ self.x_prior - Kff @ W.ravel()
        lim = self.force_limit
        if float(np.max(np.abs(F))) <= lim:
            return F
        return box_project(F, H, lim)


def _saved_design_model(path: str, setup: ControllerSetup) -> DesignModel:
    z = load_model_file(path)
    if "model_Cz" not in z or "model_z_names" not in z:
        raise ValueError(f"controller model {path!r}: expected the identified model's arrays "
                         "(model_*), saved by bench run or bench control --save-model")
    names = tuple(str(n) for n in z["model_z_names"])
    if "mu1" not in names:
        raise ValueError(f"controller model {path!r}: expected a grey-box model for lookahead")
    return DesignModel(A=z["model_A"], Bq=z["model_Bq"], Bf=z["model_Bf"], C=z["model_C"],
                       Dq=z["model_Dq"], Df=z["model_Df"], Cz=z["model_Cz"], Dz=z["model_Dz"],
                       z_names=names, dt=1.0 / setup.rate_hz,
                       wheelbase=setup.nominal.wheelbase)


class LookaheadController(LqgController):
    """The look-ahead preview LQG as a :class:`controller.api.Controller` (module docstring).

    Options (``setup.options``): ``smooth_s``, ``rough_smooth_s`` (height smoothings, s,
    defaults 0.06 and 0.02), ``road_std``, ``rough_road_std`` (observer residuals, m/s),
    ``design_speed`` (m/s, default the setup's speed or 20), ``force_margin``.
    """

    def __init__(self, setup: ControllerSetup, weights: LookaheadWeights | None = None,
                 **kwargs: object) -> None:
        super().__init__(setup, **kwargs)  # type: ignore[arg-type]
        opts = setup.options
        base = weights or LookaheadWeights()
        self.weights = LookaheadWeights(**{
            **base.__dict__,
            **{k: float(opts[k]) for k in ("road_std", "rough_road_std", "force_margin")
               if k in opts}})
        self.design_speed = float(opts.get("design_speed", setup.speed_mps or 20.0))
        self.preview = RoadPreview(setup.dt, setup.nominal.wheelbase,
                                   float(opts.get("smooth_s", 0.06)),
                                   float(opts.get("rough_smooth_s", 0.02)))
        self.law: LookaheadLqg | None = None
        self.design: LookaheadDesign | None = None
        self._live = False
        self._sent = _ZERO4.copy()
        self._misses = 0
        self._last_k: int | None = None
        if setup.model is not None:
            self._design(_saved_design_model(str(setup.model), setup))

    def _design(self, model: DesignModel) -> None:
        s = self.session
        assert s.calibration is not None
        self.design = design_lookahead(model, s.calibration.variance, self.weights,
                                       self.setup.force_limit, self.design_speed)
        self.law = LookaheadLqg(self.design, self.setup.force_limit, self.preview)

    def _design_job(self) -> Callable[[], Any]:  # the LQG's and the look-ahead's, in the child
        s = self.session
        assert s.identified is not None and s.calibration is not None
        return partial(lqg_and_lookahead, s.design_job(), s.identified.model,
                       s.calibration.variance, self.weights, self.setup.force_limit,
                       self.design_speed)

    def _adopt_design(self, result: Any) -> None:
        lqg_design, self.design = result
        self.law = LookaheadLqg(self.design, self.setup.force_limit, self.preview)
        super()._adopt_design(lqg_design)

    def _ready(self) -> bool:
        if self.law is None and self.phase == "closed_loop" and self._stage is None:
            ident = self.session.identified
            if ident is None:
                return False
            self._design(physical_design_model(self.setup.nominal, self.setup.dt)
                         if not ident.model.index("mu") else ident.model)
        return self.law is not None and self.phase == "closed_loop"

    # -- the Controller protocol ------------------------------------------------------------
    def new_sequence(self, kind: str) -> None:
        """As the LQG; a road test also empties the road buffer and restarts the observer."""
        super().new_sequence(kind)
        self.preview.reset()
        self._live, self._misses, self._last_k = False, 0, None
        self._sent = _ZERO4.copy()
        if self.law is not None:
            self.law.reset()

    def on_lookahead(self, k: int, sample: LookaheadSample) -> None:
        """The look-ahead sample that came with tick ``k`` (after that tick's IMU sample)."""
        self.preview.add(k, sample)

    def on_sample(self, k: int, imu: FloatArray) -> Command:
        """The look-ahead law's forces for tick ``k+1`` (the LQG's before it is live)."""
        if not self._ready():
            return super().on_sample(k, imu)
        if not self._live and self.preview.samples and (self._last_k is None or k <= 2):
            self._live = True
        assert self.law is not None
        s = self.session
        y = np.asarray(imu, dtype=float)[[2, 4, 3]]  # az, pitch rate q, roll rate p
        if not np.isfinite(y).all():
            return self.on_missing(k)
        assert s.calibration is not None
        if self._last_k is not None:
            for j in range(self._last_k + 1, k):
                self.law.on_missing(j, self._sent)
        self._last_k, self._misses = k, 0
        F = self.law.on_measurement(k, y - s.calibration.bias, self._sent)
        if not self._live:
            cmd = super().on_sample(k, imu)
            self._sent = cmd.forces.copy()
            return cmd
        self._sent = F.copy()
        return Command(F, _ZERO4, _ZERO4, "active")

    def on_missing(self, k: int) -> Command:
        """Hold the last force for the session's ``hold_ticks``, then zero."""
        if not self._ready() or not self._live:
            cmd = super().on_missing(k)
            if self.law is not None and self._ready():
                self.law.on_missing(k, self._sent)
                self._sent = cmd.forces.copy()
            return cmd
        assert self.law is not None
        self.law.on_missing(k, self._sent)
        self._last_k = k
        self._misses += 1
        if self._misses > self.session.config.hold_ticks:
            self._sent = _ZERO4.copy()
            return Command(_ZERO4, _ZERO4, _ZERO4, "zero")
        return Command(self._sent.copy(), _ZERO4, _ZERO4, "hold")


def lookahead(setup: ControllerSetup) -> LookaheadController:
    """The look-ahead preview LQG (campaign first, unless ``setup.model``)."""
    return LookaheadController(setup)
