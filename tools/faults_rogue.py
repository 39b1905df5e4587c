"""The rogue node of ``bench faults``: a thread on the case's bus that forges or replays frames.

Kinds (:class:`Rogue`): ``act`` forges ``ACT_*`` (counter + 1, 1.5 kN; against an authenticated
plant a random 24-bit MAC), ``plane`` forges plant status, post commands and a campaign start,
``replay`` records the genuine controller's ``ACT_*`` frames until it is set active, then sends
them again, oldest first, one per IMU sample and actuator (a replay seconds later, from an older
freshness epoch: docs/bridge-codec.md).
"""

from __future__ import annotations

import random
import threading
from collections import deque

import can

from bridge import e2e
from bridge.bus import NodeBus, open_bus
from bridge.codec import Codec
from bridge.protocol import ACT, POST, BenchCommand, FrameId, PlantMode
from tools.runfiles import enlarge_receive_buffer

ROGUE_FORCE = 1500.0  # N on every actuator: a harmful, plausible command
KINDS = ("act", "plane", "replay")
RECORD_MAX = 50_000  # frames of each ACT_* ID kept for a replay (100 s at 500 Hz)


class Rogue(threading.Thread):
    """A node that forges (or replays) frames with a valid E2E layout, one set per IMU sample.

    It follows the IMU ``Seq`` (so ReplySeq looks fresh), keeps its own E2E counters, and
    against an authenticated plant guesses the 24-bit MAC (random, seeded; CRC made right).
    """

    def __init__(self, port: int, auth: bool, seed: int, kind: str = "act") -> None:
        super().__init__(name="rogue", daemon=True)
        if kind not in KINDS:
            raise ValueError(f"rogue kind {kind!r}: expected one of {', '.join(KINDS)}")
        # NodeBus drops the echo of its own frames (the legitimate ACT_* still come through)
        raw = open_bus("udp_multicast", port=port)
        enlarge_receive_buffer(raw)
        self.bus = NodeBus(raw, (), echoes=True)
        self.codec = Codec(node="CONTROLLER")
        self.watch = Codec()
        self.auth = auth
        self.kind = kind
        self.plant_codec, self.rig_codec = Codec(node="PLANT"), Codec(node="RIG")
        self.rng = random.Random(f"rogue:{seed}")
        self.stop = threading.Event()
        self.active = threading.Event()
        self.sent = 0
        self.recorded = 0
        self._n = 0  # IMU samples seen while active (plane: forges every 50th and 500th)
        self._act_ids = {self.codec.frame_id(n) for n in ACT}
        self._tape: dict[int, deque[can.Message]] = {i: deque(maxlen=RECORD_MAX)
                                                     for i in self._act_ids}

    def run(self) -> None:
        try:
            while not self.stop.is_set():
                msg = self.bus.recv(0.05)
                if msg is None:
                    continue
                fid = msg.arbitration_id
                if fid in self._act_ids and self.kind == "replay" and not self.active.is_set():
                    self._tape[fid].append(msg)
                    self.recorded += 1
                elif fid == FrameId.IMU_Z and self.active.is_set():
                    d = self.watch.decode(msg)
                    if d.valid:
                        self._forge(int(d.signals["Seq"]))
        finally:
            self.bus.shutdown()

    def _forge(self, seq: int) -> None:
        if self.kind == "plane":
            self._forge_plane(seq)
            return
        if self.kind == "replay":
            for tape in self._tape.values():
                if tape:
                    old = tape.popleft()
                    self.bus.send(can.Message(arbitration_id=old.arbitration_id,
                                              is_extended_id=False, data=old.data))
                    self.sent += 1
            return
        for name in ACT:
            msg = self.codec.encode(name, {"ReplySeq": seq, "Force": ROGUE_FORCE, "Mode": 1})
            if self.auth:
                msg.data[5:] = self.rng.randbytes(3)
                msg.data[0] = e2e.e2e_crc(msg.data, self.codec._entry(name).state)
            self.bus.send(msg)
            self.sent += 1

    def _forge_plane(self, seq: int) -> None:
        """A plant status that restarts the sequence, four post commands, a campaign start."""
        self._n += 1
        if self._n % 50 == 0:
            self.bus.send(self.plant_codec.encode("PLANT_Status", {
                "Mode": PlantMode.road_test, "FaultFlags": 0, "DeadlineMisses": 0, "Tick": 0,
                "SimTime": 0.0}))
            for name in POST:
                self.bus.send(self.codec.encode(name, {"ReplySeq": seq, "Disp": 0.0, "Vel": 0.5}))
            self.sent += 5
        if self._n % 500 == 0:
            self.bus.send(self.rig_codec.encode("BENCH_Command", {
                "Command": BenchCommand.start_campaign, "RoadId": 0, "Speed": 0.0,
                "Duration": 0.0, "Seed": 0, "ControllerMode": 0}))
            self.sent += 1
