"""The plant node: :class:`sim.plant.Plant` on a CAN bus, one tick per clock tick.

Each tick ``k`` (docs/CONTRACTS.md): apply any bench command received, choose the inputs held
over the tick (forces: the latest valid ``ACT_*`` answer of each actuator, limited; road
velocities: the post commands in a campaign, else the running road test, else zero), send
``PLANT_Status`` (every ``rate/10`` ticks, always at tick 0 of a new sequence, *before* the IMU so
that the controller sees ``Tick = 0, SimTime = 0`` first), sample and send ``IMU_X, IMU_Y,
IMU_Z`` (``Seq = k mod 256``), integrate. Between ticks the clock polls the bus. With the CAN FD
profile (codec ``fd=True``) one ``PLANT_FD`` a tick carries sample and status and one ``CTRL_FD``
brings all forces and posts; the mapping is :mod:`sim.frames`.

Safety (each event logged on ``/events``): an actuator whose controller is late
(:class:`sim.integrity.AnswerWatch`: within 3 ticks of a silent controller) raises its FaultFlags
bit (0..3) and ramps to zero force; it re-engages, under a ramp, once answers come again in
consecutive ticks; forces are clipped and rate limited (:class:`sim.actuation.Actuation`, bit 5);
a passive road test applies zero force whatever is commanded; E2E errors set bit 4; post
velocity and travel are clipped (bit 6) and posts without a valid frame hold still.

Sequences: ``start_campaign`` and ``start_road_test`` reset the plant to rest, tick 0, forces zero.
Under the real-time clock a road test starts at the first tick after its road is built, off the
loop (:mod:`sim.road_builder`, tens of ms); under lockstep, in the tick of the command. A road test
ends after its ticks: the true metrics (:func:`sim.metrics.trace_metrics`) go to the MCAP
(``road_test_result`` event) and out as ``PLANT_Result`` frames; the plant goes idle. Truth per
tick is logged on ``/plant/truth`` during campaigns and road tests (named fields:
:mod:`sim.truth`). Each road test and campaign has an integrity record (:mod:`sim.integrity`):
deadline misses, overruns, late and missing answers, fallbacks, start jitter, ``valid``; a road
test's goes with its result, all of them in :meth:`PlantNode.stats`. A campaign's record ends at
the next sequence or ``stop``. Round trip: last IMU frame sent (``time.time``) to the receive time
of the fourth ``ACT_*``.

A plant with a look-ahead sensor (``config.lookahead``) sends ``LOOKAHEAD`` after the IMU
frames in each road-test tick (:mod:`sim.lookahead`); its settings go with ``road_test_start``.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import can
import numpy as np

from bridge.clock import Clock, percentiles_us
from bridge.codec import Codec, Decoded, Verdict
from bridge.fastenc import fast_encoders
from bridge.gcwatch import GcPacer
from bridge.latency import Durations
from bridge.mcap_log import McapLogger
from bridge.mcap_proc import ProcessLog
from bridge.protocol import ACT, BenchCommand, PlantMode
from sim.actuation import Actuation, Posts
from sim.api import PlantModel
from sim.frames import PlantFrames, Status
from sim.integrity import AnswerWatch
from sim.lookahead import LookaheadSensor, lookahead_sensor
from sim.node_config import BIT_CLIP, BIT_CTRL_INTRUDER, BIT_E2E, BIT_POST, PlantNodeConfig
from sim.plant import Plant
from sim.results import RoadResults, frame_stats
from sim.road_builder import RoadBuilder, road_request
from sim.roads import Road
from sim.truth import TOPIC as TRUTH_TOPIC
from sim.truth import declare as declare_truth
from sim.vehicle import VehicleParams

_SUSPECT = frozenset({Verdict.COUNTER_JUMP, Verdict.REPEATED})


class PlantNode:
    """The plant on a bus (see the module docstring).

    Parameters
    ----------
    bus : NodeBus-like
        ``send(msg)`` and ``recv(timeout)``; own frames already filtered.
    codec : Codec
        ``Codec(node="PLANT")``.
    clock : Clock
        :class:`bridge.clock.RealTimeClock` or :class:`bridge.clock.LockstepClock`.
    vehicle : VehicleParams
    config : PlantNodeConfig
    log : McapLogger, ProcessLog or None
    plant : PlantModel, optional
        What is simulated (default :class:`sim.plant.Plant` of ``vehicle`` and ``config``).
    """

    def __init__(self, bus: Any, codec: Codec, clock: Clock, vehicle: VehicleParams,
                 config: PlantNodeConfig, log: McapLogger | ProcessLog | None = None,
                 plant: PlantModel | None = None) -> None:
        self.bus, self.codec, self.clock, self.cfg, self.log = bus, codec, clock, config, log
        self.vehicle = vehicle
        self.plant: PlantModel = plant if plant is not None else Plant(
            vehicle, rate_hz=config.rate_hz, imu_noise=config.imu_noise, seed=config.seed,
            cg_shift=config.cg_shift)
        self.dt = 1.0 / config.rate_hz
        self.status_every = max(1, round(config.rate_hz / config.status_hz))
        self.mode = "idle"
        self.k = 0  # tick of the current sequence
        self.road: Road | None = None
        self.test_id = 0
        self.test_info: dict[str, Any] = {}
        self._pending: list[dict[str, float]] = []
        self.cmd_force = np.zeros(4)
        self.applied = np.zeros(4)
        self.watch = AnswerWatch(config.rate_hz, config.timeout_ticks, clock.kind != "lockstep")
        self.post_vel = np.zeros(4)
        self.posts = Posts(config.rate_hz, config.post_vel_limit, config.post_disp_limit)
        self.faults = 0
        self._fault_seen = 0  # bits raised since the last status
        self._timed_out = [False] * 4
        self._engaged = [False] * 4
        self.act = Actuation(config.rate_hz, config.force_limit, config.force_rate_limit,
                             config.force_ramp_s)
        self.answered = [False] * 4  # ACTs in for the last IMU sent
        self._seq_sent = -1
        self._t_sent = 0.0
        self._rt_tick = -1
        self.round_trip = Durations()
        self.sent: dict[str, int] = {}
        self._fast = fast_encoders(codec, "PLANT")
        self.road_results = RoadResults(config.rate_hz, self._send, self._event)
        self.roads = RoadBuilder(background=clock.kind != "lockstep")  # sim/road_builder.py
        self._throttle = clock.kind == "lockstep" and isinstance(log, ProcessLog)
        self.misses_by_mode: dict[str, int] = {}
        self.timeouts_by_mode: dict[str, int] = {}  # lockstep ticks that got no answer
        self.miss_ticks: list[tuple[str, int]] = []
        self.rx_frames = 0  # every frame handed to the node (for the log-completeness check)
        self.gc: GcPacer | None = None  # collections after a tick's work, not inside it
        # the log handed to its writer after a tick's work too (ProcessLog(pump="caller"))
        self._pump_log: Callable[[], None] | None = getattr(log, "pump", None)
        self.frames = PlantFrames(codec.fd)  # the bus profile (classic or CAN FD)
        self._last_y = np.zeros(6)
        self.lookahead: LookaheadSensor | None = None  # this road test's (sim/lookahead.py)
        if log is not None and config.log_truth:
            declare_truth(log)  # /plant/truth's field names (sim/truth.py)

    # -- receive -----------------------------------------------------------------------------
    def poll(self, timeout: float) -> None:
        """Receive and handle frames for at most ``timeout`` s (returns after a burst)."""
        msg = self.bus.recv(timeout)
        while msg is not None:
            self._handle(msg)
            msg = self.bus.recv(0.0)

    def ready(self) -> bool:
        """All four actuators answered the last IMU sample (lockstep)."""
        return all(self.answered)

    def _handle(self, msg: can.Message) -> None:
        self.rx_frames += 1  # authenticated already (tools.nodeguard.guard_bus)
        d = self.codec.decode(msg)
        if self.log is not None:
            self.log.log_frame(msg, "rx", d.verdict.value)
        name = d.name
        if name is None:
            return
        if name in self.frames.command_names:
            self._on_command(name, d)
        elif name == "BENCH_Command" and d.valid:
            self._pending.append(d.signals)
        elif name == "CTRL_Status" and d.valid and int(d.signals["FaultFlags"]) & BIT_CTRL_INTRUDER:
            self.note_intruder("second_talker", True, seen_by="controller")

    def note_intruder(self, kind: str, event: bool, **fields: Any) -> None:
        """Another sender's frames on the bench's IDs (``auth_reject``: a forged one refused,
        ``second_talker``): E2E fault bit, the open test's record (:mod:`sim.integrity`) and,
        when ``event``, an event."""
        self._fault_seen |= BIT_E2E
        self.watch.intruder(kind)
        if event:
            self._event(kind, **fields)

    def _on_command(self, name: str, d: Decoded) -> None:
        verdict = d.verdict
        if verdict is not Verdict.OK:  # out of counter step: a second sender (or a lost frame)
            self.watch.count("suspect_frames" if verdict in _SUSPECT else "rejected_frames")
        if not d.valid:
            self._raise(BIT_E2E, "e2e_error", frame=name, verdict=verdict.value)
            return
        cmd = self.frames.command(name, d.signals)
        if cmd is None:
            return
        watch = self.watch
        j = watch.answer(cmd.reply_seq, cmd.actuators, cmd.posts, self.k, time.perf_counter())
        if j is None:  # not fresh
            return
        current = cmd.reply_seq == (self._seq_sent & 0xFF)
        for i, force in zip(cmd.actuators, cmd.forces, strict=True):
            if watch.applies(i, j):
                self.cmd_force[i] = force
            if current and not self.answered[i]:
                self.answered[i] = True
                if all(self.answered) and self._rt_tick != self._seq_sent:
                    self._rt_tick = self._seq_sent
                    self.round_trip.append(d.timestamp - self._t_sent)
        for i, vel in zip(cmd.posts, cmd.post_vel, strict=True):
            if watch.applies(4 + i, j):
                self.post_vel[i] = vel

    def _raise(self, bit: int, kind: str, **fields: Any) -> None:
        new = not (self.faults & bit)
        self.faults |= bit
        self._fault_seen |= bit
        if new:
            self._event(kind, **fields)

    def _clear(self, bit: int, kind: str, **fields: Any) -> None:
        if self.faults & bit:
            self.faults &= ~bit
            self._event(kind, **fields)

    # -- bench commands ----------------------------------------------------------------------
    def _apply_pending(self) -> None:
        for s in self._pending:
            cmd = int(s["Command"])
            if cmd == BenchCommand.start_road_test:
                self._start_road(int(s["RoadId"]), float(s["Speed"]), float(s["Duration"]),
                                 int(s["Seed"]), int(s.get("ControllerMode", 1)))
            elif cmd == BenchCommand.start_campaign:
                self.roads.cancel()
                self._new_sequence("campaign")
                self._event("campaign_start")
            elif cmd in (BenchCommand.stop, BenchCommand.reset):
                self._event(BenchCommand(cmd).name)
                self.road = None
                self.roads.cancel()
                if cmd == BenchCommand.reset:
                    self._new_sequence("idle")
                else:
                    self.mode = "idle"
        self._pending.clear()
        try:  # lockstep: built in this tick; real time: at the first tick after it is ready
            built = self.roads.poll()
        except Exception as exc:  # a road the command asked for cannot be made: say so, go on
            self._event("bad_command", error=f"{type(exc).__name__}: {exc}")
            built = None
        if built is not None:
            self.road, self.test_info, build_s = built
            self.test_id = self.test_info["test_id"]
            self._new_sequence("road_test")
            self.plant.reserve(self.road.v.shape[0])  # the trace never grows in a tick
            self.lookahead = lookahead_sensor(self.cfg.lookahead, self.road, self.test_info)
            self._event("road_test_start", **self.test_info, build_s=round(build_s, 4),
                        **({} if self.lookahead is None else {"lookahead": self.lookahead.info()}))

    def _event(self, kind: str, **fields: Any) -> None:
        if self.log is not None:
            self.log.log_event(kind, tick=self.k, mode=self.mode, **fields)

    def _new_sequence(self, mode: str) -> None:
        self.plant.reset()
        self.mode, self.k = mode, 0
        self.cmd_force[:] = 0.0
        self.act.reset()
        self.post_vel[:] = 0.0
        self.posts.reset()
        self.watch.new_sequence(mode)
        self._seq_sent = -1
        self.answered = [False] * 4

    def _start_road(self, road_id: int, speed: float, duration: float, seed: int,
                    controller_mode: int) -> None:
        req = road_request(road_id, speed, duration, seed, controller_mode,
                           self.vehicle.params.wheelbase, self.cfg.rate_hz, self.test_id + 1)
        if req is None:
            self._event("bad_command", road_id=road_id, speed=speed, duration=duration)
        else:
            self.roads.request(*req)

    # -- one tick ----------------------------------------------------------------------------
    def _forces(self) -> np.ndarray:
        """This tick's forces (:mod:`sim.actuation`; zero commanded in a passive road test)."""
        watch = self.watch
        timed_out = watch.timed_out(0, self.k, time.perf_counter())
        engaged = watch.engage(self.k, timed_out)
        passive = self.mode == "road_test" and self.test_info.get("controller") == "passive"
        target = [0.0] * 4 if passive else self.cmd_force.tolist()
        for i in range(4):
            out = timed_out[i]
            if out != self._timed_out[i]:
                self._timed_out[i] = out
                if out:
                    self._raise(1 << i, "actuator_timeout", actuator=ACT[i][4:])
            if engaged[i] != self._engaged[i]:
                self._engaged[i] = engaged[i]
                if engaged[i] and self.faults & (1 << i):
                    self._clear(1 << i, "actuator_recovered", actuator=ACT[i][4:])
        res, limited = self.act.step(target, [not e for e in engaged])
        if limited:
            self._raise(BIT_CLIP, "force_limited", requested=target, applied=res)
        else:
            self._clear(BIT_CLIP, "force_unlimited")
        self.applied = np.array(res)
        return self.applied

    def _road_input(self) -> np.ndarray:
        if self.mode == "road_test" and self.road is not None:
            return self.road.v[self.k] if self.k < self.road.v.shape[0] else np.zeros(4)
        if self.mode != "campaign":
            return np.zeros(4)
        live = [not out for out in self.watch.timed_out(4, self.k, time.perf_counter())]
        v, limited = self.posts.step(self.post_vel, live)
        if limited:
            self._raise(BIT_POST, "post_limited", requested=self.post_vel.tolist())
        else:
            self._clear(BIT_POST, "post_unlimited")
        return v

    def _send(self, name: str, signals: dict[str, float]) -> None:
        enc = self._fast.get(name)
        msg = (enc.encode(signals) if enc is not None
               else self.codec.encode(name, signals, clip=True))
        self.bus.send(msg)
        self.sent[name] = self.sent.get(name, 0) + 1
        if self.log is not None:
            self.log.log_tx(msg)

    def _status_now(self) -> Status:
        flags = self.faults | self._fault_seen
        self._fault_seen = 0
        return Status(int(PlantMode[self.mode]), flags, self.clock.misses, self.k, self.k * self.dt)

    def _status(self) -> None:
        """A status frame alone (FD: ``PLANT_FD`` repeating the last sample and its Seq)."""
        self._send(*self.frames.status(self._status_now(), self._seq_sent & 0xFF, self._last_y))

    def tick(self) -> None:
        """One plant tick (the module docstring)."""
        self._apply_pending()
        self.watch.start_tick(self.mode, getattr(self.clock, "late_s", 0.0))
        self.road_results.poll()  # after start_tick: a finished test's record is closed
        k = self.k
        forces = self._forces()
        q = self._road_input()
        status = (self._status_now() if self.frames.fd or k % self.status_every == 0
                  else None)
        x = self.plant.state.tolist() if self._truth_on() else None
        self.plant.record = self.mode == "road_test"  # the metrics' trace; nothing else grows
        y = self.plant.tick(q, forces)
        seq = k & 0xFF
        self.answered = [False] * 4
        self._seq_sent = seq
        self._last_y = y
        for name, signals in self.frames.tick(seq, y, status):
            self._send(name, signals)
        self._t_sent = time.time()
        self.watch.sent(k, time.perf_counter())
        if self.lookahead is not None and self.mode == "road_test":  # after the sample's time
            for name, signals in self.lookahead.frames(k):
                self._send(name, signals)
        if x is not None and self.log is not None:
            self.log.log_row(TRUTH_TOPIC, [k, k * self.dt, int(PlantMode[self.mode]), *x,
                                           *q.tolist(), *forces.tolist(), *y.tolist()],
                             time.time_ns())
        self.k = k + 1
        if self.mode == "road_test" and self.road is not None and self.k >= self.road.v.shape[0]:
            self.road_results.finish(self.plant, self.road.v.shape[0],
                                     {**self.test_info, "integrity": self.watch.record})
            self.mode, self.road = "idle", None

    def _truth_on(self) -> bool:
        return self.cfg.log_truth and self.log is not None and self.mode in ("road_test",
                                                                             "campaign")

    # -- the loop ----------------------------------------------------------------------------
    def run(self, should_stop: Callable[[], bool]) -> None:
        """Tick until ``should_stop()``; then forces to zero and a last status."""
        self.clock.start()
        self.codec.start(time.time())
        self._event("plant_start", rate_hz=self.cfg.rate_hz, clock=self.clock.kind)
        try:
            while not should_stop():
                waited_for, timeouts = self.mode, getattr(self.clock, "timeouts", 0)
                self.clock.wait(self.poll, self.ready)
                if getattr(self.clock, "timeouts", 0) != timeouts:  # lockstep: no answer
                    self.timeouts_by_mode[waited_for] = self.timeouts_by_mode.get(waited_for, 0) + 1
                misses, mode, k = self.clock.misses, self.mode, self.k
                self.tick()
                self.clock.done()
                self.watch.end_tick(self.clock.misses != misses)
                if self._pump_log is not None:
                    self._pump_log()
                if self.gc is not None:
                    self.gc.poll()
                if self._throttle:
                    self.log.throttle()  # type: ignore[union-attr]
                if self.clock.misses != misses:
                    self.misses_by_mode[mode] = self.misses_by_mode.get(mode, 0) + 1
                    if len(self.miss_ticks) < 1000:
                        self.miss_ticks.append((mode, k))
        finally:
            self.watch.close()
            with contextlib.suppress(can.CanError, OSError):
                self.road_results.wait()
            self.applied[:] = 0.0
            self.cmd_force[:] = 0.0
            self.mode = "idle"
            self._event("plant_stop", ticks=self.clock.ticks, misses=self.clock.misses)
            with contextlib.suppress(can.CanError, OSError):
                self._status()

    def stats(self) -> dict[str, Any]:
        """Frames, latency, clock and results for the run summary."""
        return {"node": "plant", "clock": self.clock.summary(), "rx_frames": self.rx_frames,
                "misses_by_mode": self.misses_by_mode, "miss_ticks": self.miss_ticks,
                "lockstep_timeouts_by_mode": self.timeouts_by_mode,
                "round_trip_us": percentiles_us(self.round_trip, (50, 99, 99.9)),
                "frames": frame_stats(self.codec.stats, self.sent),
                "integrity": self.watch.records, "results": self.road_results.results}
