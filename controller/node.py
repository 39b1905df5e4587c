"""The controller node: a :class:`controller.session.ControllerSession` on a CAN bus.

Event driven: every complete IMU sample (``IMU_X``, ``IMU_Y``, ``IMU_Z`` of one ``Seq``) is
answered at once with the command for the next tick: in a campaign ``POST_*`` then ``ACT_*``,
otherwise the four ``ACT_*`` frames (``ReplySeq = Seq``). With the CAN FD profile (codec
``fd=True``) one ``PLANT_FD`` is the sample and one ``CTRL_FD`` the answer; the mapping is
:mod:`controller.frames`. Never imports ``sim``.

Phases (``CTRL_Status.Phase`` at 10 Hz and at every change, and ``phase`` events in the MCAP):
waiting (for the plant, then for the rig's ``start_campaign``) -> calibrating -> exciting ->
identifying -> designing (fit and design in a worker thread; the loop answers zero force
meanwhile) -> closed_loop (passive or active per road test, from ``BENCH_Command.ControllerMode``)
-> stopped. ``--model`` skips to closed_loop.

Sequences: the plant sends ``PLANT_Status`` (FD: ``PLANT_FD``) with ``Tick = 0, SimTime = 0``
at tick 0 of each new sequence (campaign or road test); the node then maps the next ``Seq`` to
``k = Seq`` and unwraps from there. A campaign sequence starts the session; a road-test sequence
restarts the closed loop from rest (``restart_closed_loop``): the offline timeline of
``tools.offline``.

Safety: a sample that is incomplete or fails E2E is missing; the session holds the last force
for at most ``hold_ticks`` missing ticks and then zero (it never recomputes from a stale
estimate). With the real-time clock, when no sample arrives for ``hold_ticks + 1`` ticks the node
itself sends zero force every tick and raises CTRL FaultFlags bit 0; after ``plant_timeout_s``
without IMU it stops with :class:`PlantGoneError`.

Latency: IMU frame completing the sample received (``time.perf_counter`` when ``recv`` returned)
to the last force frame sent.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from bridge.clock import follow_main_priority, percentiles_us
from bridge.codec import Codec
from bridge.errors import BenchError
from bridge.gcwatch import GcPacer
from bridge.latency import Durations
from bridge.mcap_log import McapLogger
from bridge.mcap_proc import ProcessLog
from bridge.protocol import BenchCommand, ControllerMode, Phase, PlantMode
from controller.excitation import multisine_plan
from controller.frames import ControllerFrames
from controller.session import Command, ControllerSession, SessionConfig

BIT_IMU_TIMEOUT, BIT_E2E, BIT_IDENT, BIT_DESIGN = 1, 2, 4, 8
_ZERO4 = np.zeros(4)


class PlantGoneError(BenchError):
    """No IMU frame for ``plant_timeout_s``: the plant stopped or the bus is down."""


@dataclass(frozen=True)
class ControllerNodeConfig:
    """Settings of a :class:`ControllerNode`."""

    session: SessionConfig
    plan_seed: int = 0
    campaign_periods: int | None = None
    clock: str = "realtime"
    plant_timeout_s: float = 2.0
    status_hz: float = 10.0
    model_in: Path | None = None
    model_out: Path | None = None


class ControllerNode:
    """The controller on a bus (see the module docstring)."""

    def __init__(self, bus: Any, codec: Codec, config: ControllerNodeConfig,
                 log: McapLogger | ProcessLog | None = None,
                 on_progress: Callable[[ControllerNode], None] | None = None) -> None:
        self.bus, self.codec, self.cfg, self.log = bus, codec, config, log
        self.rate_hz = config.session.rate_hz
        self.dt = 1.0 / self.rate_hz
        self.on_progress = on_progress
        self.session: ControllerSession | None = None
        if config.model_in is not None:
            self.session = ControllerSession.from_model(config.model_in, config.session)
        # built now, not at the campaign's tick 0 (plan and session take ~170 ms: 85 samples
        # at 500 Hz the plant would wait for and fall back on)
        self._campaign: ControllerSession | None = (
            self._campaign_session() if config.model_in is None else None)
        self.plant_seen = False
        self.road_mode = "active"
        self._next_mode = "active"
        self.last_k: int | None = None
        self.phase = "waiting"
        self.faults = 0
        self._fault_seen = 0
        self.error = ""
        self._worker: threading.Thread | None = None
        self._worker_error: str | None = None
        self.model_saved: Path | None = None
        self.latency = Durations()
        self.latency_phase: dict[str, Durations] = {}
        self.sent: dict[str, int] = {}
        self.frames = ControllerFrames(codec)  # the bus profile (classic or CAN FD)
        self._last_sample = time.monotonic()
        self._last_imu = time.monotonic()
        self._last_status = 0.0
        self._last_zero = 0.0
        self.campaign_ticks = 0
        self.samples = 0
        self._post_hold = _ZERO4.copy()
        self._throttle = config.clock == "lockstep" and isinstance(log, ProcessLog)
        self.rx_frames = 0  # every frame handed to the node (for the log-completeness check)
        self.sign: Callable[[can.Message], can.Message] | None = None  # SecOC of ACT_*
        self.gc: GcPacer | None = None  # collections in the slack after an answer

    # -- sending -----------------------------------------------------------------------------
    def _send_fast(self, name: str, signals: dict[str, float]) -> can.Message:
        msg = self.frames.enc[name].encode(signals)
        if self.sign is not None:
            msg = self.sign(msg)
        self.bus.send(msg)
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

    def status(self) -> None:
        """Send ``CTRL_Status`` now."""
        s = self.session
        pct = 0.0 if s is None else 100.0 * s.progress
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
            if not d.valid:
                self._flag(BIT_E2E, "imu_e2e_error", True, frame=name, verdict=d.verdict.value)
            else:
                sent = self._on_imu(name, d.signals, t_rx)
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
        s = self.session
        if s is None or self._worker is not None or s.phase in ("waiting", "stopped", "fault"):
            if self._worker is not None and s is not None:  # posts hold while fitting
                return self._answer(seq, Command(_ZERO4, self._post_hold, _ZERO4,
                                                 "identifying"), True, False)
            return self._zero(seq)
        if s.phase in ("calibrating", "exciting"):
            cmd = s.on_sample(k, y)
            if s.phase == "identifying":
                self.campaign_ticks = s.campaign_ticks
                self._post_hold = cmd.post_disp.copy()
                self._start_worker()
            else:
                self._set_phase(s.phase)
            return self._answer(seq, cmd, True, True)
        if s.phase == "closed_loop":
            if self.road_mode != "active":
                return self._zero(seq)
            try:
                cmd = s.on_sample(k, y)
            except ValueError as exc:  # tick bookkeeping lost: start again from rest
                if self.log is not None:
                    self.log.log_event("closed_loop_restart", reason=str(exc), tick=k)
                s.restart_closed_loop()
                return self._zero(seq)
            return self._answer(seq, cmd, False, True)
        return self._zero(seq)

    def _new_sequence(self, plant_mode: int) -> None:
        self.last_k = None
        self.frames.reset()
        s = self.session
        if plant_mode == PlantMode.campaign and (s is None or s.phase == "waiting"):
            s = self.session = self._campaign or self._campaign_session()
            self._campaign = None
            s.start()
            self._set_phase("calibrating", campaign_s=s.plan.n_samples / s.config.rate_hz)
        elif plant_mode == PlantMode.road_test and s is not None and s.phase == "closed_loop":
            self.road_mode = self._next_mode
            if self.road_mode == "active":
                s.restart_closed_loop()
            if self.log is not None:
                self.log.log_event("road_test", mode=self.road_mode)

    def _campaign_session(self) -> ControllerSession:
        cfg = replace(self.cfg.session, autostart=False, auto_advance=False)
        extra = ({} if self.cfg.campaign_periods is None
                 else {"n_periods": int(self.cfg.campaign_periods)})
        plan = multisine_plan(cfg.rate_hz, seed=self.cfg.plan_seed, **extra)  # type: ignore[arg-type]
        return ControllerSession(cfg, plan)

    def _on_bench(self, sig: dict[str, float]) -> None:
        cmd = int(sig["Command"])
        if cmd == BenchCommand.start_road_test:  # takes effect at the plant's tick 0 of the test
            mode = int(sig.get("ControllerMode", ControllerMode.active))
            self._next_mode = ControllerMode(mode).name

    # -- identification worker ---------------------------------------------------------------
    def _start_worker(self) -> None:
        self._set_phase("identifying", campaign_ticks=self.campaign_ticks)
        self._worker = threading.Thread(target=self._fit_and_design, name="identify", daemon=True)
        self._worker.start()

    def _fit_and_design(self) -> None:
        s = self.session
        assert s is not None
        follow_main_priority()  # below the loop, above other processes (GIL hand-over)
        try:
            s.identify()
        except (ValueError, np.linalg.LinAlgError, RuntimeError) as exc:
            self._worker_error = f"identification failed: {exc}"
            return
        try:
            s.design()
        except (ValueError, np.linalg.LinAlgError, RuntimeError) as exc:
            self._worker_error = f"design failed: {exc}"

    def _worker_done(self) -> None:
        w = self._worker
        if w is None or w.is_alive():
            if w is not None and self.session is not None and self.session.phase == "designing":
                self._set_phase("designing")
            return
        self._worker = None
        s = self.session
        assert s is not None
        if self._worker_error is not None:
            self.error = self._worker_error
            bit = BIT_IDENT if self.error.startswith("ident") else BIT_DESIGN
            self._flag(bit, "fault", True, error=self.error)
            s.phase = "fault"
            self._set_phase("fault", error=self.error)
            return
        self._set_phase("designing")
        self.save_model()
        self._set_phase("closed_loop")

    def save_model(self) -> None:
        """Write the model file (``model_out``) and attach it to the MCAP."""
        s = self.session
        if s is None or self.cfg.model_out is None:
            return
        path = s.save_model(self.cfg.model_out)
        self.model_saved = path
        if self.log is not None:
            self.log.attach(path.name, path.read_bytes(), "application/x-npz")
            ident = s.identified
            self.log.log_event("model", path=str(path), campaign_ticks=self.campaign_ticks,
                               order=None if ident is None else ident.order)

    # -- the loop ----------------------------------------------------------------------------
    def _housekeeping(self) -> None:
        now = time.monotonic()
        self._worker_done()
        if now - self._last_status >= 1.0 / self.cfg.status_hz:
            self.status()
            if self.on_progress is not None:
                self.on_progress(self)
        if now - self._last_imu > self.cfg.plant_timeout_s:
            for _ in range(64):  # frames queued: this process was starved, the plant lives
                pending = self.bus.recv(0.0)
                if pending is None:
                    break
                self._handle(pending, time.perf_counter())
                if self._last_imu > now:
                    return
            raise PlantGoneError(f"no IMU frame for {self.cfg.plant_timeout_s:g} s: the plant "
                            "stopped or the bus is down")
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
        if self.session is not None:
            self._set_phase("closed_loop", model=str(self.cfg.model_in))
        self.status()
        self._last_imu = self._last_sample = time.monotonic()
        next_house = 0.0
        try:
            while not should_stop():
                msg = self.bus.recv(self.dt)
                if msg is not None:
                    self._handle(msg, time.perf_counter())
                now = time.monotonic()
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
