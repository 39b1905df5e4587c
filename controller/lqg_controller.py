"""The bench's own controllers as :class:`controller.api.Controller` implementations.

:class:`LqgController` wraps a :class:`controller.session.ControllerSession`: it waits for a
campaign (phase ``waiting`` asks the rig for one), runs the noise calibration and the multisine
campaign (commands with ``posts``), identifies and designs (in a background thread on a bus, so
the loop keeps answering: zero force, posts held, meanwhile; inline offline), then closes the loop
with the LQG (or the wheelbase-preview LQG); each road test restarts the estimator from rest.
From a saved model it starts in closed loop. :func:`lqg` and :func:`preview_lqg` are its
factories; :class:`controller.api.Passive` is the third built-in.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import replace

import numpy as np

from bridge.clock import follow_main_priority
from controller.api import Command, ControllerSetup, FloatArray
from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig

_ZERO4 = np.zeros(4)
_IDLE = ("waiting", "stopped", "fault")

#: GIL switch interval while the background identification and design run, s.
WORKER_SWITCH_INTERVAL_S = 1e-4


class LqgController:
    """Campaign, identification and LQG closed loop (see the module docstring).

    Parameters
    ----------
    setup : ControllerSetup
        ``model`` set: start in closed loop from that file.
    preview : bool
        The wheelbase-preview LQG (needs ``setup.speed_mps``).
    background : bool, optional
        Identify and design in a thread (a bus node) instead of inline on the next sample
        (default: in a thread unless ``setup.offline``).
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
        self._worker: threading.Thread | None = None
        self._worker_error: str | None = None
        self._post_hold = _ZERO4.copy()
        self.error = ""

    # -- what the node reads -----------------------------------------------------------------
    @property
    def phase(self) -> str:
        """The session's phase; ``identifying`` while the background fit runs."""
        self._poll()
        if self._worker is not None:
            return "designing" if self.session.phase == "designing" else "identifying"
        return self.session.phase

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
        if self._worker is not None:
            self._worker.join(timeout)
        return self.phase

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
        if phase in ("identifying", "designing") and self._worker is not None:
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
        if s.phase == "identifying" and self.background:
            self._post_hold = cmd.post_disp.copy()
            self._worker = threading.Thread(target=self._fit_and_design, name="identify",
                                            daemon=True)
            self._worker.start()
        return cmd

    def on_missing(self, k: int) -> Command:
        """The session's hold-then-zero policy for a lost sample."""
        if self.phase in ("calibrating", "exciting", "closed_loop"):
            return self.session.on_missing(k)
        return Command(_ZERO4, _ZERO4, _ZERO4, "idle")

    # -- background identification ----------------------------------------------------------
    def _fit_and_design(self) -> None:
        follow_main_priority()  # below the loop, above other processes (GIL hand-over)
        # The design's search is seconds of Python bytecode: at the default 5 ms switch
        # interval the loop thread waits for the GIL longer than a tick (the campaign's end
        # saw 216 late answers and 24 one-tick fallbacks); at 0.1 ms: 49 and 8 (20 us: no better).
        interval = sys.getswitchinterval()
        sys.setswitchinterval(min(interval, WORKER_SWITCH_INTERVAL_S))
        try:
            self._identify_and_design()
        finally:
            sys.setswitchinterval(interval)

    def _identify_and_design(self) -> None:
        s = self.session
        try:
            s.identify()
        except (ValueError, np.linalg.LinAlgError, RuntimeError) as exc:
            self._worker_error = f"identification failed: {exc}"
            return
        try:
            s.design()
        except (ValueError, np.linalg.LinAlgError, RuntimeError) as exc:
            self._worker_error = f"design failed: {exc}"

    def _poll(self) -> None:
        w = self._worker
        if w is None or w.is_alive():
            return
        self._worker = None
        if self._worker_error is not None:
            self.error = self._worker_error
            self.session.phase, self.session.error = "fault", self.error


def lqg(setup: ControllerSetup) -> LqgController:
    """The identified LQG (campaign first, unless ``setup.model``)."""
    return LqgController(setup)


def preview_lqg(setup: ControllerSetup) -> LqgController:
    """The identified LQG with wheelbase preview (needs ``setup.speed_mps``)."""
    return LqgController(setup, preview=True)
