"""The controller's frame profiles: received frames -> samples and plant status; answers -> frames.

Classic (``dbc/suspension.dbc``, ``BenchBus`` classic): a sample is ``IMU_X, IMU_Y, IMU_Z`` of
one ``Seq`` (assembled here), the plant status is ``PLANT_Status``; the answer is ``POST_*``
(campaign only) then ``ACT_*``. CAN FD: one ``PLANT_FD`` is a whole sample *and* the status; the
answer is one ``CTRL_FD`` (posts zero when they are not driven: the plant ignores them outside
a campaign). :class:`FastEncoder` encodes the answer frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np

from bridge import e2e
from bridge.codec import Codec

ACT = ("ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR")
POST = ("POST_FL", "POST_FR", "POST_RL", "POST_RR")
CORNERS = ("FL", "FR", "RL", "RR")
IMU = {"IMU_X": (0, "AccelX", 3, "RollRate"), "IMU_Y": (1, "AccelY", 4, "PitchRate"),
       "IMU_Z": (2, "AccelZ", 5, "YawRate")}
_FD_SAMPLE = ("AccelX", "AccelY", "AccelZ", "RollRate", "PitchRate", "YawRate")


class FastEncoder:
    """Encode one plain DBC message (little-endian integer signals) with E2E, ~5x cantools.

    Same rounding and saturation as ``Codec.encode(..., clip=True)``; its own alive counter
    (the node sends each of these messages through this encoder only). Written here because the
    compute-and-send latency budget is ~100 us and cantools' ``encode`` costs ~20 us a frame.
    """

    def __init__(self, codec: Codec, name: str) -> None:
        spec = codec.spec(name)
        self.frame_id, self.extended, self.length = spec.frame_id, spec.is_extended_id, spec.length
        self.state = e2e.data_id_state(spec.data_id)
        self.fd = codec.fd
        self.counter = 0
        self.fields = {
            s.name: (s.start, s.length, s.scale, s.offset,
                     round(((s.minimum if s.minimum is not None else -1e30) - s.offset) / s.scale),
                     round(((s.maximum if s.maximum is not None else 1e30) - s.offset) / s.scale))
            for s in spec.message.signals if s.name not in ("CRC", "Counter")}

    def encode(self, signals: dict[str, float]) -> can.Message:
        v = 0
        for name, (start, length, scale, offset, lo, hi) in self.fields.items():
            raw = round((signals[name] - offset) / scale)
            raw = lo if raw < lo else hi if raw > hi else raw
            v |= (raw & ((1 << length) - 1)) << start
        data = bytearray(v.to_bytes(self.length, "little"))
        e2e.protect(data, self.state, self.counter)
        self.counter = (self.counter + 1) & 0x0F
        return can.Message(arbitration_id=self.frame_id, is_extended_id=self.extended, data=data,
                           is_fd=self.fd, bitrate_switch=self.fd, check=False)


@dataclass(frozen=True)
class PlantStatus:
    """The status fields the controller uses (from ``PLANT_Status`` or ``PLANT_FD``)."""

    mode: int
    tick: int
    sim_time: float  # s

    @property
    def new_sequence(self) -> bool:
        """Tick 0 at time 0: the plant starts a sequence (campaign or road test) now."""
        return self.tick == 0 and self.sim_time == 0.0


class ControllerFrames:
    """The profile of ``codec`` (``codec.fd``); see the module docstring."""

    def __init__(self, codec: Codec) -> None:
        self.fd = codec.fd
        self.sample_names = frozenset({"PLANT_FD"} if self.fd else IMU)
        self._parts: dict[int, list[float | None]] = {}
        names = ("CTRL_FD",) if self.fd else (*ACT, *POST)
        self.enc = {n: FastEncoder(codec, n) for n in names}

    def reset(self) -> None:
        """Forget partly received samples (new sequence)."""
        self._parts.clear()

    def status(self, name: str, sig: dict[str, float]) -> PlantStatus | None:
        """The plant status in a valid frame, if it carries one."""
        if name == ("PLANT_FD" if self.fd else "PLANT_Status"):
            return PlantStatus(int(sig["Mode"]), int(sig["Tick"]), float(sig["SimTime"]))
        return None

    def sample(self, name: str, sig: dict[str, float]) -> tuple[int, np.ndarray] | None:
        """``(Seq, y)`` once a sample is complete (y: ax, ay, az m/s^2, p, q, r rad/s)."""
        seq = int(sig["Seq"])
        if self.fd:
            return seq, np.array([sig[s] for s in _FD_SAMPLE], dtype=float)
        i, a, j, r = IMU[name]
        part = self._parts.get(seq)
        if part is None:
            if len(self._parts) > 4:
                self._parts.clear()
            part = self._parts[seq] = [None] * 6
        part[i], part[j] = sig[a], sig[r]
        if any(v is None for v in part):
            return None
        del self._parts[seq]
        return seq, np.array(part, dtype=float)

    def answer(self, seq: int, forces: np.ndarray, post_disp: np.ndarray, post_vel: np.ndarray,
               posts: bool, active: bool) -> list[tuple[str, dict[str, float]]]:
        """The frames answering sample ``seq`` in send order (forces N, posts m and m/s)."""
        mode = 1 if active else 0
        if self.fd:
            sig: dict[str, float] = {"ReplySeq": seq}
            for i, c in enumerate(CORNERS):
                sig[f"Force_{c}"] = forces[i]
                sig[f"Mode_{c}"] = mode
                sig[f"Disp_{c}"] = post_disp[i] if posts else 0.0
                sig[f"Vel_{c}"] = post_vel[i] if posts else 0.0
            return [("CTRL_FD", sig)]
        out: list[tuple[str, dict[str, float]]] = []
        if posts:
            out += [(n, {"ReplySeq": seq, "Disp": post_disp[i], "Vel": post_vel[i]})
                    for i, n in enumerate(POST)]
        out += [(n, {"ReplySeq": seq, "Force": forces[i], "Mode": mode})
                for i, n in enumerate(ACT)]
        return out
