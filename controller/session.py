"""The transport-free controller: calibration, campaign, identification, design, closed loop.

Both the offline lockstep runner (``tools.offline``) and the bus node drive one
:class:`ControllerSession` with :meth:`~ControllerSession.on_sample` (``k``, the 6-channel IMU
sample of tick ``k``), which returns the :class:`Command` for tick ``k+1`` (docs/CONTRACTS.md).

Phases: ``waiting -> calibrating -> exciting -> identifying -> designing -> closed_loop``
(``stopped`` and ``fault`` on request or error). The campaign is an
:class:`~controller.excitation.ExcitationPlan` whose first ``calibration_samples`` ticks are all
zero (noise calibration); every campaign sample is fed to a
:class:`~controller.frf.StreamingFrf`; with ``stop_early`` the campaign ends once every input has
converged. Identification (grey-box by default, :mod:`controller.greybox`; or black-box,
``controller.blackbox`` + ``controller.reduction``) and design (:mod:`controller.design`) run
inline on the next sample (offline), or, with ``auto_advance=False``, wherever the caller runs
:meth:`identify_job` and :meth:`design_job` (the bus node: a child process); meanwhile the
command is zero force.

Missing samples (a gap in ``k``, a NaN sample, or :meth:`on_missing`): in closed loop the
estimator only time-updates (with the forces the plant actually held); the force is *held* for
up to ``hold_ticks`` missing ticks (never recomputed from an open-loop prediction), then zero;
after a gap longer than that, the estimator re-converges on ``resync_ticks`` fresh samples at
zero force before the LQG re-engages. A campaign sample that is missing is replaced by the last
one received (counted in :attr:`missing_campaign_samples`).

Written by hand: the state machine and the bookkeeping.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.api import Command
from controller.calibration import NoiseCalibration
from controller.design import (
    DesignModel,
    DesignReport,
    DesignWeights,
    Lqg,
    RoadAdaptive,
    design_lqg,
)
from controller.excitation import ExcitationPlan, multisine_plan
from controller.frf import FrfEstimate, StreamingFrf
from controller.identify import IdentifiedModel, identify
from controller.kalman import SteadyStateKalman
from controller.model_file import load_model_file
from fullcar import ACTUATOR_RATE_LIMIT, FullCarParams

FloatArray = NDArray[np.float64]
#: IMU channel indices of the three measured outputs [az, q (pitch rate), p (roll rate)].
IMU_OUTPUTS = (2, 4, 3)
_ZERO4 = np.zeros(4)


@dataclass(frozen=True)
class SessionConfig:
    """Settings of a :class:`ControllerSession`.

    Attributes
    ----------
    rate_hz : float
        Sample rate, Hz.
    method : {"grey-box", "black-box"}
    nominal : FullCarParams
        The user's nominal vehicle: grey-box starting guess, rattle space, wheelbase.
    force_limit : float
        Actuator saturation, N.
    force_rate_limit : float or None
        The actuators' largest force change, N/s: the LQG's commands respect it (None: no rate
        limit; set it to the plant's ``--force-rate-limit`` when that is changed).
    weights : DesignWeights or None
        LQR/observer weights (None: the defaults for the calibrated noise).
    preview_speed : float or None
        Vehicle speed, m/s, for the wheelbase-preview LQG (``controller.preview``); None: the
        plain LQG.
    hold_ticks, resync_ticks : int
        Missing-sample policy (see the module docstring).
    stop_early : bool
        End the campaign once the FRF estimate of every input has converged.
    auto_advance : bool
        Run identification and design inline on the next sample.
    autostart : bool
        Leave ``waiting`` on the first sample (else call :meth:`ControllerSession.start`).
    """

    rate_hz: float = 500.0
    method: str = "grey-box"
    nominal: FullCarParams = field(default_factory=FullCarParams)
    force_limit: float = 5000.0
    force_rate_limit: float | None = ACTUATOR_RATE_LIMIT
    weights: DesignWeights | None = None
    preview_speed: float | None = None
    hold_ticks: int = 3
    resync_ticks: int = 50
    stop_early: bool = False
    auto_advance: bool = True
    autostart: bool = True

    def __post_init__(self) -> None:
        for name in ("rate_hz", "force_limit"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"controller {name}={v!r}: expected a finite number > 0")
        r = self.force_rate_limit
        if r is not None and not (isinstance(r, int | float) and math.isfinite(r) and r > 0):
            raise ValueError(f"controller force_rate_limit={r!r}: expected a finite number > 0 "
                             "N/s or None")


class ControllerSession:
    """The controller state machine (see the module docstring).

    Parameters
    ----------
    config : SessionConfig
    plan : ExcitationPlan, optional
        The campaign (default ``multisine_plan(config.rate_hz)``).
    """

    def __init__(self, config: SessionConfig | None = None,
                 plan: ExcitationPlan | None = None) -> None:
        self.config = config or SessionConfig()
        if self.config.method not in ("grey-box", "black-box"):
            raise ValueError(f"method={self.config.method!r}: expected 'grey-box' or 'black-box'")
        self.plan = plan or multisine_plan(self.config.rate_hz)
        if abs(self.plan.rate_hz - self.config.rate_hz) > 1e-9:
            raise ValueError(f"plan rate {self.plan.rate_hz} Hz: expected the session's "
                             f"{self.config.rate_hz} Hz")
        self.phase = "waiting"
        self.error = ""
        self.frf_estimator = StreamingFrf(self.plan)
        self._u = self.plan.inputs()
        self._zr = self.plan.post_displacement()
        self._k0: int | None = None  # tick of plan index 0
        self._campaign_end: int | None = None
        self._last_k: int | None = None
        self._last_y = np.zeros(3)
        self.missing_campaign_samples = 0
        self.calibration: NoiseCalibration | None = None
        self.frf: FrfEstimate | None = None
        self.identified: IdentifiedModel | None = None
        self.report: DesignReport | None = None
        self.lqg: Lqg | None = None
        self._sent = _ZERO4.copy()  # force of the last command returned (acts until replaced)
        self._misses = 0
        self._resync = 0
        self.record: list[tuple[int, FloatArray]] = []
        self.recording = False

    # -- public API -------------------------------------------------------------------------
    @property
    def progress(self) -> float:
        """Progress of the current phase in [0, 1] (campaign: share of ticks fed)."""
        if self.phase in ("calibrating", "exciting"):
            return self.frf_estimator.fraction_done()
        return 1.0 if self.phase in ("closed_loop", "identifying", "designing") else 0.0

    @property
    def campaign_ticks(self) -> int:
        """Ticks the campaign took (calibration included; 0 before it ended)."""
        return int(self._campaign_end or 0)

    def start(self) -> None:
        """Leave ``waiting``: the next command starts the campaign."""
        if self.phase == "waiting":
            self.phase = "calibrating"

    def stop(self) -> None:
        self.phase = "stopped"

    def on_sample(self, k: int, imu: FloatArray) -> Command:
        """Handle the IMU sample ``[ax, ay, az, p, q, r]`` of tick ``k``; command tick ``k+1``."""
        sample = np.asarray(imu, dtype=float).reshape(-1)
        if sample.shape != (6,):
            raise ValueError(f"IMU sample of shape {sample.shape}: expected (6,)")
        values = sample.tolist()  # six values: plain floats beat numpy's reductions
        if not all(map(math.isfinite, values)):
            return self.on_missing(k)
        if self._last_k is not None and k <= self._last_k:
            raise ValueError(f"tick k={k}: expected > the last tick {self._last_k}")
        y = np.array([values[i] for i in IMU_OUTPUTS])
        gap = 0 if self._last_k is None else k - self._last_k - 1
        if self.phase == "closed_loop":
            return self._closed_loop(k, y, gap)
        for j in range(gap):
            self._campaign_sample(self._last_k + 1 + j if self._last_k is not None else 0,
                                  self._last_y, missing=True)
        self._last_k = k
        return self._campaign_sample(k, y)

    def on_missing(self, k: int) -> Command:
        """Tick ``k`` passed without a (valid) sample."""
        if self.phase == "closed_loop":
            assert self.lqg is not None
            gap = 0 if self._last_k is None else max(k - self._last_k - 1, 0)
            for _ in range(gap + 1):
                self.lqg.on_missing(self._sent)
                self._misses += 1
            self._last_k = k
            if self._misses > self.config.hold_ticks:
                self._resync = self.config.resync_ticks
                return self._send(_ZERO4, "zero")
            return self._send(self._sent, "hold")
        if self._last_k is not None and k <= self._last_k:
            return self._send(_ZERO4, "idle")
        self._last_k = k
        return self._campaign_sample(k, self._last_y, missing=True)

    def identify_job(self) -> Callable[[], IdentifiedModel]:
        """The identification as a picklable job (run it anywhere, give its result to
        :meth:`adopt_identified`); the campaign's FRFs and noise calibration are fixed here."""
        self.frf = self.frf_estimator.estimate()
        self.calibration = self.calibration or self.frf_estimator.calibration()
        cfg = self.config
        return partial(identify, self.frf, cfg.method, cfg.nominal, cfg.rate_hz)

    def adopt_identified(self, model: IdentifiedModel) -> IdentifiedModel:
        """Take the identified model (phase ``identifying`` -> ``designing``)."""
        self.identified = model
        self.phase = "designing"
        return model

    def identify(self) -> IdentifiedModel:
        """Fit the model to the campaign's FRFs (phase ``identifying`` -> ``designing``)."""
        return self.adopt_identified(self.identify_job()())

    def design_job(self) -> Callable[[], tuple[Lqg, DesignReport]]:
        """The design on the identified model as a picklable job (its result goes to
        :meth:`engage`)."""
        if self.identified is None or self.calibration is None:
            raise ValueError("design: expected an identified model and a noise calibration")
        cfg = self.config
        return partial(design_lqg, self.identified.model, self.calibration.variance,
                       method=cfg.method, weights=cfg.weights, force_limit=cfg.force_limit,
                       nominal=cfg.nominal, preview_speed=cfg.preview_speed,
                       force_rate_limit=cfg.force_rate_limit)

    def design(self) -> Lqg:
        """Design the LQG on the identified model (phase ``designing`` -> ``closed_loop``)."""
        lqg, report = self.design_job()()
        self.engage(lqg, report)
        return lqg

    def engage(self, lqg: Lqg, report: DesignReport | None = None) -> None:
        """Enter closed loop with ``lqg`` (estimator from rest; its commands held to the
        configured force rate limit)."""
        rate = self.config.force_rate_limit
        lqg.rate_step = None if rate is None else rate / self.config.rate_hz
        self.lqg, self.report = lqg, report
        self.lqg.reset()
        self._misses = 0
        self._resync = 0
        self._sent = _ZERO4.copy()
        self.phase = "closed_loop"

    def restart_closed_loop(self) -> None:
        """A new run from rest: estimator reset, tick bookkeeping cleared, recording emptied."""
        if self.lqg is None:
            raise ValueError("restart_closed_loop: no LQG designed yet")
        self.engage(self.lqg, self.report)
        self._last_k = None
        self.record = []

    # -- internals --------------------------------------------------------------------------
    def _send(self, forces: FloatArray, mode: str, post_disp: FloatArray | None = None,
              post_vel: FloatArray | None = None, posts: bool = False) -> Command:
        self._sent = np.asarray(forces, dtype=float).copy()
        disp = self._zr[-1] if post_disp is None and self._k0 is not None else post_disp
        return Command(self._sent.copy(), _ZERO4.copy() if disp is None else disp.copy(),
                       _ZERO4.copy() if post_vel is None else post_vel.copy(), mode, posts)

    def _plan_command(self, j: int, mode: str) -> Command:
        return self._send(self._u[j, 4:], mode, self._zr[j], self._u[j, :4], posts=True)

    def _campaign_sample(self, k: int, y: FloatArray, missing: bool = False) -> Command:
        if self.phase in ("stopped", "fault"):
            return self._send(_ZERO4, self.phase)
        if self.phase == "waiting":
            if not self.config.autostart:
                return self._send(_ZERO4, "idle")
            self.phase = "calibrating"
        if self._k0 is None:
            self._k0 = k + 1
            return self._plan_command(0, "calibrating")
        if self.phase in ("calibrating", "exciting"):
            j = k - self._k0
            if missing:
                self.missing_campaign_samples += 1
            else:
                self._last_y = y
            self.frf_estimator.add(self._u[j:j + 1], y[None, :])
            if j + 1 == self.plan.calibration_samples:
                self.calibration = self.frf_estimator.calibration()
                self.phase = "exciting"
            done = j + 1 >= self.plan.n_samples
            if (not done and self.config.stop_early and self.phase == "exciting"
                    and (j + 1 - self.plan.calibration_samples) % self.plan.period_samples == 0
                    and self.frf_estimator.periods_done().min() >= 2
                    and bool(np.all(self.frf_estimator.converged()))):
                done = True
            if not done:
                return self._plan_command(j + 1, self.phase)
            self._campaign_end = j + 1
            self.phase = "identifying"
            return self._send(_ZERO4, "identifying", self._zr[j + 1], posts=True)
        if self.phase in ("identifying", "designing") and self.config.auto_advance:
            try:
                if self.phase == "identifying":
                    self.identify()
                self.design()
            except (ValueError, np.linalg.LinAlgError) as exc:
                self.phase, self.error = "fault", str(exc)
            return self._send(_ZERO4, self.phase)
        return self._send(_ZERO4, self.phase)

    def _closed_loop(self, k: int, y: FloatArray, gap: int) -> Command:
        assert self.lqg is not None
        bias = self.calibration.bias if self.calibration is not None else np.zeros(3)
        if gap > self.config.resync_ticks:  # a long silence (a design): from rest, not a
            self.lqg.reset()                # prediction tick by tick through it, in one tick;
            self._sent = _ZERO4.copy()      # the plant's actuator timeout zeroed the forces
            self._misses += gap
        else:
            for _ in range(gap):  # ticks nobody reported: the plant held the last command
                self.lqg.on_missing(self._sent)
                self._misses += 1
        if self._misses > self.config.hold_ticks:
            self._resync = max(self._resync, self.config.resync_ticks)
        self._misses = 0
        self._last_k = k
        F_k = self._sent
        F_next = self.lqg.on_measurement(y - bias, F_k)
        if self.recording:
            self.record.append((k, self.lqg.output_estimate(F_k)))
        if self._resync > 0:
            self._resync -= 1
            return self._send(_ZERO4, "resync")
        return self._send(F_next, "active")

    # -- persistence --------------------------------------------------------------------------
    def save_model(self, path: str | Path) -> Path:
        """Write the identified model, FRFs, calibration and controller matrices (npz)."""
        if self.lqg is None or self.calibration is None:
            raise ValueError("save_model: nothing designed yet (phase "
                             f"{self.phase!r}): expected closed_loop")
        data: dict[str, Any] = {
            "rate_hz": self.config.rate_hz, "method": self.config.method,
            "force_limit": self.lqg.force_limit, "K": self.lqg.K,
            "bias": self.calibration.bias, "noise_variance": self.calibration.variance,
            "calibration_samples": self.calibration.n_samples,
        }
        for name in ("A", "Bf", "C", "Df", "M", "L", "P"):
            data[f"kf_{name}"] = getattr(self.lqg.kf, name)
        if self.lqg.H is not None:  # the saturation metric (see Lqg)
            data["lqr_H"] = self.lqg.H
        if self.lqg.rough is not None:  # the road-adaptive gain (see RoadAdaptive)
            data["rough_K"] = self.lqg.rough.K
            data["rough_levels"] = np.array(self.lqg.rough.levels)
            if self.lqg.rough.H is not None:
                data["rough_H"] = self.lqg.rough.H
        if self.identified is not None:
            data.update(self.identified.arrays())
        if self.frf is not None:
            data.update(frf_freqs_hz=self.frf.freqs_hz, frf_H=self.frf.H,
                        frf_coherence=self.frf.coherence, frf_variance=self.frf.variance)
        out = Path(path)
        with out.open("wb") as fh:
            np.savez(fh, **data)
        return out

    @classmethod
    def from_model(cls, path: str | Path, config: SessionConfig | None = None) -> ControllerSession:
        """A session that starts directly in closed loop from :meth:`save_model`'s file."""
        src = Path(path)
        z = load_model_file(src)  # read whole and checked: shapes, finite, a stable loop
        kf = SteadyStateKalman(**{n: z[f"kf_{n}"] for n in ("A", "Bf", "C", "Df", "M", "L", "P")})
        rate = float(z["rate_hz"])
        K, limit = z["K"], float(z["force_limit"])
        cal = NoiseCalibration(z["bias"], z["noise_variance"], int(z["calibration_samples"]))
        method = str(z["method"])
        H = z.get("lqr_H")
        base = config or SessionConfig(rate_hz=rate, method=method)
        if abs(base.rate_hz - rate) > 1e-9:
            raise ValueError(f"controller model {str(src)!r} at {rate} Hz: expected "
                             f"{base.rate_hz} Hz")
        session = cls(base, plan=None)
        session.calibration = cal
        rough = None
        if "rough_K" in z:
            lo, hi = (float(v) for v in z["rough_levels"])
            rough = RoadAdaptive(z["rough_K"], z.get("rough_H"), (lo, hi), rate)
        session.engage(Lqg(kf=kf, K=K, force_limit=limit, H=H, rough=rough))
        return session


def design_model_of(session: ControllerSession) -> DesignModel:
    """The design model the session identified (for studies and the offline report)."""
    if session.identified is None:
        raise ValueError("no identified model yet")
    return session.identified.model
