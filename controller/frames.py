"""The controller's frame profiles: received frames -> samples and plant status; answers -> frames.

Classic (``dbc/suspension.dbc``, ``BenchBus`` classic): a sample is ``IMU_X, IMU_Y, IMU_Z`` of
one ``Seq`` (assembled here), the plant status is ``PLANT_Status``; the answer is ``POST_*``
(campaign only) then ``ACT_*``. CAN FD: one ``PLANT_FD`` is a whole sample *and* the status; the
answer is one ``CTRL_FD`` (posts zero when they are not driven: the plant ignores them outside
a campaign). :class:`bridge.fastenc.FastEncoder` encodes the answer frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bridge.codec import Codec
from bridge.fastenc import FastEncoder
from bridge.protocol import ACT, CORNERS, POST, ActuatorMode

IMU = {"IMU_X": (0, "AccelX", 3, "RollRate"), "IMU_Y": (1, "AccelY", 4, "PitchRate"),
       "IMU_Z": (2, "AccelZ", 5, "YawRate")}
_FD_SAMPLE = ("AccelX", "AccelY", "AccelZ", "RollRate", "PitchRate", "YawRate")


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
        mode = int(ActuatorMode.active if active else ActuatorMode.passive)
        # plain floats: numpy scalars double the encoder's cost
        f, d, v = (np.asarray(forces).tolist(), np.asarray(post_disp).tolist(),
                   np.asarray(post_vel).tolist())
        if self.fd:
            sig: dict[str, float] = {"ReplySeq": seq}
            for i, c in enumerate(CORNERS):
                sig[f"Force_{c}"] = f[i]
                sig[f"Mode_{c}"] = mode
                sig[f"Disp_{c}"] = d[i] if posts else 0.0
                sig[f"Vel_{c}"] = v[i] if posts else 0.0
            return [("CTRL_FD", sig)]
        out: list[tuple[str, dict[str, float]]] = []
        if posts:
            out += [(n, {"ReplySeq": seq, "Disp": d[i], "Vel": v[i]})
                    for i, n in enumerate(POST)]
        out += [(n, {"ReplySeq": seq, "Force": f[i], "Mode": mode})
                for i, n in enumerate(ACT)]
        return out
