"""The plant's frame profiles: node state <-> the frames of the classic or the CAN FD profile.

Classic (``dbc/suspension.dbc``, ``BenchBus`` classic): each tick ``PLANT_Status`` when due,
then ``IMU_X, IMU_Y, IMU_Z``; commands come as ``ACT_FL..RR`` (one force each) and
``POST_FL..RR`` (one post each). CAN FD: each tick one ``PLANT_FD`` (the sample *and* the status,
so no ``PLANT_Status``); commands come as one ``CTRL_FD`` (four forces and four posts).

The plant node (:mod:`sim.node`) keeps its tick, safety and lockstep logic; it asks the profile
which frames to send and what a received command means (:class:`Command`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge.protocol import ACT, CORNERS, POST

_ALL = (0, 1, 2, 3)


@dataclass(frozen=True)
class Status:
    """Plant status fields (``PLANT_Status`` / the status part of ``PLANT_FD``)."""

    mode: int
    fault_flags: int  # bits 0..6 (docs: PLANT_Status FaultFlags)
    deadline_misses: int
    tick: int
    sim_time: float  # s


@dataclass(frozen=True)
class Command:
    """What one received command frame says (forces in N, post velocities in m/s)."""

    reply_seq: int
    actuators: tuple[int, ...]  # indices 0..3 (FL, FR, RL, RR) whose force this frame sets
    forces: tuple[float, ...]
    posts: tuple[int, ...]  # indices whose post velocity this frame sets
    post_vel: tuple[float, ...]


class PlantFrames:
    """One profile's mapping (``fd`` False: classic, True: CAN FD); see the module docstring."""

    def __init__(self, fd: bool) -> None:
        self.fd = fd
        self.command_names = frozenset({"CTRL_FD"} if fd else {*ACT, *POST})
        self.act_names = ("CTRL_FD",) if fd else ACT  # frames carrying forces (SecOC, stats)

    def tick(self, seq: int, y: np.ndarray,
             status: Status | None) -> list[tuple[str, dict[str, float]]]:
        """Frames of one tick, in send order: sample ``y`` (ax, ay, az m/s^2, p, q, r rad/s)
        with ``Seq = seq``; ``status`` when due (classic) or every tick (FD: required)."""
        v = y.tolist()  # plain floats: numpy scalars double the encoder's cost
        if self.fd:
            if status is None:
                raise ValueError("the FD profile sends the status with every sample")
            return [("PLANT_FD", {"Seq": seq, "AccelX": v[0], "AccelY": v[1], "AccelZ": v[2],
                                  "RollRate": v[3], "PitchRate": v[4], "YawRate": v[5],
                                  **_fd_status(status)})]
        out = [] if status is None else [self.status(status)]
        out += [("IMU_X", {"Seq": seq, "AccelX": v[0], "RollRate": v[3]}),
                ("IMU_Y", {"Seq": seq, "AccelY": v[1], "PitchRate": v[4]}),
                ("IMU_Z", {"Seq": seq, "AccelZ": v[2], "YawRate": v[5]})]
        return out

    def status(self, status: Status, seq: int = 0,
               y: np.ndarray | None = None) -> tuple[str, dict[str, float]]:
        """A status frame alone (classic ``PLANT_Status``; FD: ``PLANT_FD`` repeating the last
        sample ``y`` with its ``seq``, which the controller drops as a duplicate)."""
        if self.fd:
            yy = np.zeros(6) if y is None else y
            return self.tick(seq, yy, status)[0]
        return ("PLANT_Status", {
            "Mode": status.mode, "FaultFlags": status.fault_flags & 0x7F,
            "DeadlineMisses": min(status.deadline_misses, 63), "Tick": status.tick & 0xFFFF,
            "SimTime": min(status.sim_time, 10485.75)})

    def command(self, name: str, sig: dict[str, float]) -> Command | None:
        """The meaning of a valid received frame ``name`` (None: not a command)."""
        seq = int(sig.get("ReplySeq", -1))
        if self.fd:
            if name != "CTRL_FD":
                return None
            return Command(seq, _ALL, tuple(sig[f"Force_{c}"] for c in CORNERS),
                           _ALL, tuple(sig[f"Vel_{c}"] for c in CORNERS))
        if name in ACT:
            return Command(seq, (ACT.index(name),), (sig["Force"],), (), ())
        if name in POST:
            return Command(seq, (), (), (POST.index(name),), (sig["Vel"],))
        return None


def result_frames(m: dict[str, Any], tyre_loads: np.ndarray,
                  test_id: int) -> list[dict[str, float]]:
    """The seven ``PLANT_Result`` frames (both profiles) of the road-test metrics ``m``
    (:func:`sim.metrics.trace_metrics`); ``tyre_loads``: RMS dynamic tyre loads FL..RR, N."""
    rows = [("HeaveAccPeak", m["peak_zddot_m"], "HeaveAccRms", m["rms_zddot_m"]),
            ("PitchAccPeak", m["peak_thetaddot"], "PitchAccRms", m["rms_thetaddot"]),
            ("RollAccPeak", m["peak_phiddot"], "RollAccRms", m["rms_phiddot"]),
            ("TyreLoadRms1", tyre_loads[0], "TyreLoadRms2", tyre_loads[1]),
            ("TyreLoadRms3", tyre_loads[2], "TyreLoadRms4", tyre_loads[3]),
            ("PeakMu1", m["peak_mu"][0], "PeakMu2", m["peak_mu"][1]),
            ("PeakMu3", m["peak_mu"][2], "PeakMu4", m["peak_mu"][3])]
    return [{"Index": idx, "TestId": test_id, a: va, b: vb}
            for idx, (a, va, b, vb) in enumerate(rows)]


def _fd_status(s: Status) -> dict[str, float]:
    return {"Mode": s.mode, "FaultFlags": s.fault_flags & 0xFF,
            "DeadlineMisses": min(s.deadline_misses, 0xFFFF), "Tick": s.tick & 0xFFFF_FFFF,
            "SimTime": min(s.sim_time, 4294967.295)}
