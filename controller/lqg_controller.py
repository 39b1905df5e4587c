"""The bench's own controllers as :class:`controller.api.Controller` implementations.

:class:`LqgController` wraps a :class:`controller.session.ControllerSession`: it waits for a
campaign (phase ``waiting`` asks the rig for one), runs the noise calibration and the multisine
campaign (commands with ``posts``), identifies and designs (on a bus in a child process,
:class:`controller.worker.JobProcess`, so the loop keeps answering: zero force, posts held,
meanwhile; inline offline), then closes the loop with the LQG (or the wheelbase-preview LQG);
each road test restarts the estimator from rest. From a saved model it starts in closed loop.
:func:`lqg` and :func:`preview_lqg` are its factories; :class:`controller.api.Passive` is the
third built-in.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from controller.api import Command, ControllerSetup, FloatArray
from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig
from controller.worker import CHILD_NICE, JobError, JobProcess

_ZERO4 = np.zeros(4)
_IDLE = ("waiting", "stopped", "fault")
#: What the job process imports while the rig waits (identification and design; python-control
#: and scipy.signal by name: the design modules load them at first use).
_WARM = ("controller.identify", "controller.design", "control", "scipy.signal")


class LqgController:
    """Campaign, identification and LQG closed loop (see the module docstring).

    Parameters
    ----------
    setup : ControllerSetup
        ``model`` set: start in closed loop from that file.
    preview : bool
        The wheelbase-preview LQG (needs ``setup.speed_mps``).
    background : bool, optional
        Identify and design in a child process (a bus node) instead of inline on the next
        sample (default: in a child process unless ``setup.offline``); the process starts with
        the controller (it imports while the rig waits) and ends with :meth:`close`.
    session_config : SessionConfig, optional
        Full session settings (hold and resync ticks, weights, ...); default from ``setup``.
    """

    def __init__(self, setup: ControllerSetup, *, preview: bool = False,
                 background: bool | None = None,
                 session_config: SessionConfig | None = None) -> None:
        if background is None:
            background = not setup.offline
        if preview and setup.speed_mps is None:
            raise ValueError("preview-lqg: expected the road speed in advance (offline runs); "
                             "on a bus use lqg")
        base = session_config or SessionConfig(
            rate_hz=setup.rate_hz, method=setup.method, nominal=setup.nominal,
            force_limit=setup.force_limit)
        cfg = replace(base, autostart=False, auto_advance=not background,
                      preview_speed=setup.speed_mps if preview else None)
        self.setup, self.background = setup, background
        if setup.model is not None:
            self.session = ControllerSession.from_model(setup.model, cfg)
        else:
            extra = ({} if setup.campaign_periods is None
                     else {"n_periods": int(setup.campaign_periods)})
            plan = multisine_plan(cfg.rate_hz, seed=setup.seed, **extra)  # type: ignore[arg-type]
            self.session = ControllerSession(cfg, plan)
        self._jobs: JobProcess | None = None
        self._stage: str | None = None  # "identifying" or "designing" while a job runs
        self._post_hold = _ZERO4.copy()
        self.error = ""
        if background and setup.model is None:  # below the loop, unless the plant waits
            self._jobs = JobProcess(_WARM, nice=0 if setup.clock == "lockstep" else CHILD_NICE)

    # -- what the node reads -----------------------------------------------------------------
    @property
    def phase(self) -> str:
        """The session's phase (``identifying``, ``designing`` while the child works)."""
        if self._stage is not None:
            self._poll(0.0)
        return self._stage or self.session.phase

    @property
    def progress(self) -> float:
        """Progress of the current phase, 0..1."""
        return self.session.progress

    @property
    def campaign_ticks(self) -> int:
        """Ticks the campaign took (0 before it ended)."""
        return self.session.campaign_ticks

    def save_model(self, path: str) -> str:
        """Write the identified model (npz); returns the path."""
        return str(self.session.save_model(path))

    def wait(self, timeout: float | None = None) -> str:
        """Wait for a background identification and design to end; returns the phase."""
        end = None if timeout is None else time.monotonic() + timeout
        while self._poll(None if end is None else max(end - time.monotonic(), 0.0)):
            if end is not None and time.monotonic() >= end:
                break
        return self.phase

    def close(self) -> None:
        """End the job process (a running design is abandoned)."""
        if self._jobs is not None:
            self._jobs.close()
            self._jobs = None

    # -- the Controller protocol ------------------------------------------------------------
    def new_sequence(self, kind: str) -> None:
        """A campaign starts the campaign (once); a road test restarts the closed loop."""
        s = self.session
        if kind == "campaign" and s.phase == "waiting":
            s.start()
        elif kind == "road_test" and self.phase == "closed_loop":
            s.restart_closed_loop()

    def on_sample(self, k: int, imu: FloatArray) -> Command:
        """The session's command for tick ``k+1`` (zero force outside its active phases)."""
        s = self.session
        phase = self.phase
        if self._stage is not None:
            return Command(_ZERO4, self._post_hold, _ZERO4, "identifying", posts=True)
        if phase in _IDLE:
            return Command(_ZERO4, _ZERO4, _ZERO4, phase)
        if phase == "closed_loop":
            try:
                return s.on_sample(k, imu)
            except ValueError:  # tick bookkeeping lost (k went back): start again from rest
                s.restart_closed_loop()
                return Command(_ZERO4, _ZERO4, _ZERO4, "restart")
        cmd = s.on_sample(k, imu)
        if s.phase == "identifying" and self._jobs is not None:
            self._post_hold = cmd.post_disp.copy()
            # the FRF estimate too is built off the tick (the session only answers from now)
            self._submit("identifying", s.identify_job, build=True)
        return cmd

    def on_missing(self, k: int) -> Command:
        """The session's hold-then-zero policy for a lost sample."""
        if self.phase in ("calibrating", "exciting", "closed_loop"):
            return self.session.on_missing(k)
        return Command(_ZERO4, _ZERO4, _ZERO4, "idle")

    # -- background identification ----------------------------------------------------------
    def _design_job(self) -> Callable[[], Any]:
        """The design job; its result goes to :meth:`_adopt_design`."""
        return self.session.design_job()

    def _adopt_design(self, result: Any) -> None:
        self.session.engage(*result)

    def _submit(self, stage: str, job: Callable[[], Any], build: bool = False) -> None:
        assert self._jobs is not None
        self._stage = stage
        self._jobs.submit(job, build)  # its failures come back from result()

    def _poll(self, timeout: float | None) -> bool:
        """Take a finished job's result; returns whether a job still runs."""
        if self._stage is None or self._jobs is None:
            return False
        stage = self._stage
        try:
            done, result = self._jobs.result(timeout)
        except JobError as exc:
            self._fail(str(exc))
            return False
        if not done:
            return True
        if stage == "identifying":
            self.session.adopt_identified(result)
            self._stage = "designing"  # a failure from here on is the design's
            try:
                job = self._design_job()
            except ValueError as exc:  # nothing to design from
                self._fail(str(exc))
                return False
            self._submit("designing", job)
        else:
            self._stage = None
            self._adopt_design(result)
        return self._stage is not None

    def _fail(self, why: str) -> None:
        what = "identification" if self._stage == "identifying" else "design"
        self._stage = None
        self.error = f"{what} failed: {why}"
        self.session.phase, self.session.error = "fault", self.error


def lqg(setup: ControllerSetup) -> LqgController:
    """The identified LQG (campaign first, unless ``setup.model``)."""
    return LqgController(setup)


def preview_lqg(setup: ControllerSetup) -> LqgController:
    """The identified LQG with wheelbase preview (needs ``setup.speed_mps``)."""
    return LqgController(setup, preview=True)
