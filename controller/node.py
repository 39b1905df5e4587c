"""The controller node: any :class:`controller.api.Controller` on a CAN bus.

Event driven: every complete IMU sample (``IMU_X``, ``IMU_Y``, ``IMU_Z`` of one ``Seq``) is
answered at once with the command for the next tick: in a campaign ``POST_*`` then ``ACT_*``,
otherwise the four ``ACT_*`` frames (``ReplySeq = Seq``). With the CAN FD profile (codec
``fd=True``) one ``PLANT_FD`` is the sample and one ``CTRL_FD`` the answer; the mapping is
:mod:`controller.frames`. Never imports ``sim``.

The node handles the bus, the timing, the safety and the logging; what to answer is the
controller's (default: :class:`controller.lqg_controller.LqgController` built from the config).

Phases (``CTRL_Status.Phase`` at 10 Hz and at every change, and ``phase`` events in the MCAP):
the controller's ``phase`` (``closed_loop`` if it has none). The built-in LQG: waiting (for the
rig's ``start_campaign``) -> calibrating -> exciting -> identifying -> designing (in a
child process; the loop answers zero force meanwhile) -> closed_loop -> stopped; ``--model``
starts in closed_loop. Once the controller reaches closed_loop after a campaign its model is
saved (``model_out``, if it has ``save_model``) by a helper thread, so the loop does not wait
for the write (:meth:`ControllerNode.sync` and the end of :meth:`ControllerNode.run` do); a
controller in phase fault raises FaultFlags bit 2 (identification) or 3 (design) by its
``error``.

Sequences: the plant sends ``PLANT_Status`` (FD: ``PLANT_FD``) with ``Tick = 0, SimTime = 0``
at tick 0 of each new sequence (campaign or road test); the node then maps the next ``Seq`` to
``k = Seq`` and unwraps from there, and tells the controller (``new_sequence``). A road test the
rig commands passive (``BENCH_Command.ControllerMode``) is answered with zero force without
asking the controller: the offline timeline of ``tools.offline``.

Safety: a sample that is incomplete or fails E2E is missing (a gap in ``k``; the built-in LQG
holds the last force for at most ``hold_ticks`` missing ticks and then zero). With the real-time
clock, when no sample arrives for ``hold_ticks + 1`` ticks the node itself sends zero force every
tick and raises CTRL FaultFlags bit 0; after ``plant_timeout_s`` without IMU it stops with
:class:`PlantGoneError` (before the first IMU frame, after ``plant_start_timeout_s``: a plant
started beside the controller may take longer to come up than a live one may stay silent). A
controller that raises ``ValueError`` is answered with zero force for that sample and told a
new road test (logged ``closed_loop_restart``).

Look-ahead: a valid ``LOOKAHEAD`` frame in an active road test goes to the controller's
optional ``on_lookahead(k, sample)`` (:mod:`controller.lookahead`), ``k`` unwrapped from its
``Seq`` against the last sample's tick.

Latency: IMU frame completing the sample received (``time.perf_counter`` when ``recv`` returned)
to the last force frame sent.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from bridge.clock import percentiles_us
from bridge.codec import Codec
from bridge.errors import BenchError
from bridge.gcwatch import GcPacer
from bridge.latency import Durations
from bridge.mcap_log import McapLogger
from bridge.mcap_proc import ProcessLog
from bridge.protocol import BenchCommand, ControllerMode, Phase, PlantMode
from controller.api import Command, Controller, ControllerSetup, as_command
from controller.background import Background
from controller.frames import ControllerFrames
from controller.lookahead import sample_from_frame, sample_tick
from controller.lqg_controller import LqgController
from controller.session import ControllerSession, SessionConfig

BIT_IMU_TIMEOUT, BIT_E2E, BIT_IDENT, BIT_DESIGN = 1, 2, 4, 8
BIT_INTRUDER = 64  # a second talker or a forged frame seen (tools.nodeguard)
_ZERO4 = np.zeros(4)
#: Command modes sent with the actuators' Mode bit 0 (the controller is not acting).
_IDLE_MODES = frozenset({"waiting", "idle", "identifying", "designing", "stopped", "fault",
                         "restart"})


class PlantGoneError(BenchError):
    """No IMU frame for ``plant_timeout_s`` (``plant_start_timeout_s`` before the first one)."""


@dataclass(frozen=True)
class ControllerNodeConfig:
    """Settings of a :class:`ControllerNode`."""

    session: SessionConfig
    plan_seed: int = 0
    campaign_periods: int | None = None
    clock: str = "realtime"
    plant_timeout_s: float = 2.0
    plant_start_timeout_s: float | None = None  # None: plant_timeout_s
    status_hz: float = 10.0
    model_in: Path | None = None
    model_out: Path | None = None


def default_controller(config: ControllerNodeConfig) -> LqgController:
    """The built-in LQG for ``config`` (identification and design in a child process)."""
    s = config.session
    setup = ControllerSetup(rate_hz=s.rate_hz, nominal=s.nominal, force_limit=s.force_limit,
                            seed=config.plan_seed, method=s.method,
                            campaign_periods=config.campaign_periods, model=config.model_in,
                            clock=config.clock)
    return LqgController(setup, session_config=s)


class ControllerNode:
    """The controller on a bus (see the module docstring).

    Parameters
    ----------
    bus : NodeBus-like
        ``send(msg)`` and ``recv(timeout)``.
    codec : Codec
        ``Codec(node="CONTROLLER")``.
    config : ControllerNodeConfig
    log : McapLogger, ProcessLog or None
    on_progress : callable, optional
        Called with the node at every status (a progress view).
    controller : Controller, optional
        What answers the samples (default :func:`default_controller` of ``config``).
    """

    def __init__(self, bus: Any, codec: Codec, config: ControllerNodeConfig,
                 log: McapLogger | ProcessLog | None = None,
                 on_progress: Callable[[ControllerNode], None] | None = None,
                 controller: Controller | None = None) -> None:
        self.bus, self.codec, self.cfg, self.log = bus, codec, config, log
        self.rate_hz = config.session.rate_hz
        self.dt = 1.0 / self.rate_hz
        self.on_progress = on_progress
        self.controller: Controller = (controller if controller is not None
                                       else default_controller(config))
        self._campaign_run = False
        self.plant_seen = False
        self.road_mode = "active"
        self._next_mode = "active"
        self.last_k: int | None = None
        self.phase = "waiting"
        self.faults = 0
        self._fault_seen = 0
        self.error = ""
        self.model_saved: Path | None = None
        self._saver = Background("save-model")  # a ~2 ms npz write: two ticks at 1 kHz
        self.latency = Durations()
        self.latency_phase: dict[str, Durations] = {}
        self.sent: dict[str, int] = {}
        self.frames = ControllerFrames(codec)  # the bus profile (classic or CAN FD)
        self._last_sample = time.monotonic()
        self._last_imu = time.monotonic()
        self._imu_seen = False
        self._last_status = 0.0
        self._last_zero = 0.0
        self.campaign_ticks = 0
        self.samples = 0
        self._throttle = config.clock == "lockstep" and isinstance(log, ProcessLog)
        self.rx_frames = 0  # every frame handed to the node (for the log-completeness check)
        self.gc: GcPacer | None = None  # collections in the slack after an answer
        # the log handed to its writer in that slack too (ProcessLog(pump="caller"))
        self._pump_log: Callable[[], None] | None = getattr(log, "pump", None)

    # -- sending -----------------------------------------------------------------------------
    def _send_fast(self, name: str, signals: dict[str, float]) -> can.Message:
        msg = self.frames.enc[name].encode(signals)
        self.bus.send(msg)  # signed there (tools.nodeguard.guard_bus)
        self.sent[name] = self.sent.get(name, 0) + 1
        return msg

    def _send(self, name: str, signals: dict[str, float]) -> None:
        msg = self.codec.encode(name, signals, clip=True)
        self.bus.send(msg)
        self.sent[name] = self.sent.get(name, 0) + 1
        if self.log is not None:
            self.log.log_tx(msg)

    def _answer(self, seq: int, cmd: Command, posts: bool, active: bool) -> list[can.Message]:
        return [self._send_fast(n, sig) for n, sig in self.frames.answer(
            seq, cmd.forces, cmd.post_disp, cmd.post_vel, posts, active)]

    def _zero(self, seq: int) -> list[can.Message]:
        return self._answer(seq, Command(_ZERO4, _ZERO4, _ZERO4, "zero"), False, False)

    @property
    def session(self) -> ControllerSession | None:
        """The built-in LQG's session (None for another controller)."""
        return getattr(self.controller, "session", None)

    def controller_phase(self) -> str:
        """The controller's phase (``closed_loop`` if it does not say)."""
        return str(getattr(self.controller, "phase", "closed_loop"))

    def status(self) -> None:
        """Send ``CTRL_Status`` now."""
        pct = 100.0 * float(getattr(self.controller, "progress", 1.0))
        flags = (self.faults | self._fault_seen) & 0xFF
        self._fault_seen = 0
        self._send("CTRL_Status", {"Phase": Phase[self.phase], "Channel": 0,
                                   "Progress": round(pct), "FaultFlags": flags})
        self._last_status = time.monotonic()

    def _set_phase(self, phase: str, **fields: Any) -> None:
        if phase != self.phase:
            self.phase = phase
            if self.log is not None:
                self.log.log_event("phase", phase=phase, tick=self.last_k, **fields)
            self.status()

    def note_intruder(self, kind: str, event: bool, **fields: Any) -> None:
        """Another sender's frames on the bench's IDs: FaultFlags bit 6 in the next status (the
        plant marks its test) and, when ``event``, an event."""
        self._fault_seen |= BIT_INTRUDER
        if event and self.log is not None:
            self.log.log_event(kind, tick=self.last_k, **fields)

    def _flag(self, bit: int, kind: str, on: bool, **fields: Any) -> None:
        if on and not self.faults & bit:
            self.faults |= bit
            self._fault_seen |= bit
            if self.log is not None:
                self.log.log_event(kind, tick=self.last_k, **fields)
        elif not on and self.faults & bit:
            self.faults &= ~bit
            if self.log is not None:
                self.log.log_event(kind + "_cleared", tick=self.last_k)

    # -- receiving ---------------------------------------------------------------------------
    def feed(self, msg: can.Message) -> None:
        """Handle one frame now, as if just received (a recorded log: ``bench identify``)."""
        self._handle(msg, time.perf_counter())

    def _handle(self, msg: can.Message, t_rx: float) -> None:
        self.rx_frames += 1
        d = self.codec.decode(msg)
        name = d.name
        sent: list[can.Message] = []
        st = None if name is None or not d.valid else self.frames.status(name, d.signals)
        if st is not None:  # before the sample: PLANT_FD carries both
            self.plant_seen = True
            if st.new_sequence:
                self._new_sequence(st.mode)
        if name in self.frames.sample_names:
            self._last_imu = time.monotonic()
            self._imu_seen = True
            if not d.valid:
                self._flag(BIT_E2E, "imu_e2e_error", True, frame=name, verdict=d.verdict.value)
            else:
                sent = self._on_imu(name, d.signals, t_rx)
        elif name == "LOOKAHEAD" and d.valid:
            self._on_lookahead(d.signals)
        elif name == "BENCH_Command" and d.valid:
            self._on_bench(d.signals)
        if self.log is not None:
            self.log.log_frame(msg, "rx", d.verdict.value)
            for m in sent:
                self.log.log_tx(m)
            if sent and self._throttle:
                # time spent waiting for our own log is not time the plant was silent
                self._last_imu += self.log.throttle()  # type: ignore[union-attr]

    def _on_imu(self, name: str, sig: dict[str, float], t_rx: float) -> list[can.Message]:
        got = self.frames.sample(name, sig)
        if got is None:
            return []
        seq, y = got
        if self.last_k is None:
            k = seq
        else:
            delta = (seq - self.last_k) & 0xFF
            if delta == 0 or delta > 128:  # duplicate or reordered old sample
                return []
            k = self.last_k + delta
        self.last_k = k
        self.samples += 1
        self._last_sample = time.monotonic()
        self._flag(BIT_IMU_TIMEOUT, "imu_timeout", False)
        sent = self._sample(k, seq, y)
        lat = time.perf_counter() - t_rx
        self.latency.append(lat)
        key = self.phase if self.phase != "closed_loop" else f"closed_loop_{self.road_mode}"
        series = self.latency_phase.get(key)
        if series is None:
            series = self.latency_phase[key] = Durations()
        series.append(lat)
        return sent

    def _sample(self, k: int, seq: int, y: np.ndarray) -> list[can.Message]:
        c = self.controller
        if self.phase == "closed_loop" and self.road_mode != "active":
            return self._zero(seq)  # a passive road test: the controller is not asked
        try:
            cmd = as_command(c.on_sample(k, y))
        except ValueError as exc:  # e.g. tick bookkeeping lost: start again from rest
            if self.log is not None:
                self.log.log_event("closed_loop_restart", reason=str(exc), tick=k)
            c.new_sequence("road_test")
            return self._zero(seq)
        self._sync_phase()
        return self._answer(seq, cmd, cmd.posts, cmd.mode not in _IDLE_MODES)

    def _new_sequence(self, plant_mode: int) -> None:
        self.last_k = None
        self.frames.reset()
        if plant_mode == PlantMode.campaign:
            self.controller.new_sequence("campaign")
            self._campaign_run = True
            s = self.session
            extra = {} if s is None else {"campaign_s": s.plan.n_samples / self.rate_hz}
            self._sync_phase(**extra)
        elif plant_mode == PlantMode.road_test and self.controller_phase() == "closed_loop":
            self.road_mode = self._next_mode
            if self.road_mode == "active":
                self.controller.new_sequence("road_test")
            if self.log is not None:
                self.log.log_event("road_test", mode=self.road_mode)

    def _on_lookahead(self, sig: dict[str, float]) -> None:
        """A look-ahead sample goes to a controller with ``on_lookahead`` (active road test)."""
        feed = getattr(self.controller, "on_lookahead", None)
        if feed is not None and self.last_k is not None and self.road_mode == "active":
            feed(sample_tick(self.last_k, int(sig["Seq"])), sample_from_frame(sig))

    def _on_bench(self, sig: dict[str, float]) -> None:
        cmd = int(sig["Command"])
        if cmd == BenchCommand.start_road_test:  # takes effect at the plant's tick 0 of the test
            mode = int(sig.get("ControllerMode", ControllerMode.active))
            self._next_mode = ControllerMode(mode).name

    # -- the controller's phase --------------------------------------------------------------
    def sync(self) -> str:
        """Report the controller's phase now (status, events, model saved); returns it."""
        self._sync_phase()
        self._saver.wait()
        return self.phase

    def _sync_phase(self, **fields: Any) -> None:
        phase = self.controller_phase()
        if phase == self.phase:
            return
        if phase == "identifying":
            self.campaign_ticks = int(getattr(self.controller, "campaign_ticks", 0))
            fields["campaign_ticks"] = self.campaign_ticks
        elif phase == "fault":
            self.error = str(getattr(self.controller, "error", "") or "controller fault")
            bit = BIT_IDENT if self.error.startswith("ident") else BIT_DESIGN
            self._flag(bit, "fault", True, error=self.error)
            fields["error"] = self.error
        elif phase == "closed_loop" and self._campaign_run:
            self.campaign_ticks = int(getattr(self.controller, "campaign_ticks", 0))
            if self.phase == "identifying":
                self._set_phase("designing")
            self._saver.start(self.save_model)
        self._set_phase(phase, **fields)

    def save_model(self) -> None:
        """Write the model file (``model_out``) and attach it to the MCAP."""
        save = getattr(self.controller, "save_model", None)
        if save is None or self.cfg.model_out is None:
            return
        path = Path(save(self.cfg.model_out))
        self.model_saved = path
        if self.log is not None:
            self.log.attach(path.name, path.read_bytes(), "application/x-npz")
            ident = None if self.session is None else self.session.identified
            self.log.log_event("model", path=str(path), campaign_ticks=self.campaign_ticks,
                               order=None if ident is None else ident.order)

    # -- the loop ----------------------------------------------------------------------------
    def _housekeeping(self) -> None:
        now = time.monotonic()
        self._sync_phase()
        if now - self._last_status >= 1.0 / self.cfg.status_hz:
            self.status()
            if self.on_progress is not None:
                self.on_progress(self)
        silence = self.cfg.plant_timeout_s
        if not self._imu_seen and self.cfg.plant_start_timeout_s is not None:
            silence = self.cfg.plant_start_timeout_s
        if now - self._last_imu > silence:
            for _ in range(64):  # frames queued: this process was starved, the plant lives
                pending = self.bus.recv(0.0)
                if pending is None:
                    break
                self._handle(pending, time.perf_counter())
                if self._last_imu > now:
                    return
            why = (": the plant stopped" if self._imu_seen
                   else " since the start: no plant came up,") + " or the bus is down"
            raise PlantGoneError(f"no IMU frame for {silence:g} s{why}")
        hold = self.cfg.session.hold_ticks
        if (self.cfg.clock == "realtime" and self.plant_seen
                and now - self._last_sample > (hold + 1) * self.dt
                and now - self._last_zero >= self.dt):
            self._last_zero = now
            late = int((now - self._last_sample) / self.dt)
            seq = ((self.last_k or 0) + late) & 0xFF
            self._flag(BIT_IMU_TIMEOUT, "imu_timeout", True, commanded="zero force")
            for m in self._zero(seq):
                if self.log is not None:
                    self.log.log_tx(m)

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Serve until ``should_stop()``; then zero force and phase ``stopped``.

        Raises
        ------
        PlantGoneError
            After ``plant_timeout_s`` without IMU frames (zero force was sent first).
        """
        self._sync_phase(**({} if self.cfg.model_in is None else {"model": str(self.cfg.model_in)}))
        self.status()
        self._last_imu = self._last_sample = time.monotonic()
        next_house = pumped = 0.0
        answered = self.samples
        pump = self._pump_log
        try:
            while not should_stop():
                msg = self.bus.recv(self.dt)
                if msg is not None:
                    self._handle(msg, time.perf_counter())
                now = time.monotonic()
                if pump is not None and (self.samples != answered or now - pumped > 0.01):
                    answered, pumped = self.samples, now  # after an answer, or a quiet 10 ms
                    pump()
                if msg is None or now >= next_house:
                    next_house = now + 0.002
                    self._housekeeping()
                    if self.gc is not None:
                        self.gc.poll()
        finally:
            try:
                for m in self._zero(((self.last_k or 0) + 1) & 0xFF):
                    if self.log is not None:
                        self.log.log_tx(m)
                self._set_phase("stopped")
            except (can.CanError, OSError):
                pass
            finally:
                self._saver.wait()

    def stats(self) -> dict[str, Any]:
        """Frames, latency and phase for the run summary."""
        st = self.codec.stats
        received = {n: s.frames for n, s in st.messages.items() if s.frames}
        errors = {n: s.crc_error + s.repeated + s.wrong_length + s.decode_error
                  for n, s in st.messages.items() if s.frames}
        return {"node": "controller", "phase": self.phase, "error": self.error,
                "rx_frames": self.rx_frames,
                "samples": self.samples, "campaign_ticks": self.campaign_ticks,
                "campaign_s": self.campaign_ticks / self.rate_hz,
                "latency_us": percentiles_us(self.latency, (50, 99, 99.9)),
                "latency_us_by_phase": {k: percentiles_us(v, (50, 99))
                                        for k, v in self.latency_phase.items()},
                "frames": {"sent": dict(self.sent), "received": received, "e2e_errors": errors,
                           "lost": {n: s.lost for n, s in st.messages.items() if s.lost}},
                "model": None if self.model_saved is None else str(self.model_saved)}
