"""The plain-script baseline of ``loop_bench``: the bench's job as a user's short script.

Two processes on the udp bus, no logging, no safety, no real-time priority:

- ``plant``: each tick (:class:`bridge.clock.RealTimeClock`) sends ``IMU_X``, ``IMU_Y``,
  ``IMU_Z`` encoded with cantools from ``dbc/suspension.dbc``, CRC-8 (SAE J1850 over the data ID
  and payload, a 256-entry table) in byte 0, alive counter in byte 1; the round trip is the
  ``IMU_Z`` send time to the fourth ``ACT_*`` answering it (its receive time);
- ``controller``: decodes the three with cantools and checks their CRC, does one Kalman update
  and LQR of a 14-state model in numpy, encodes the four ``ACT_*`` with cantools and the CRC and
  sends them. Compute + send: ``recv`` of ``IMU_Z`` returned -> the fourth ``send`` returned (the
  span the bench's controller reports).

The model is seeded random (14 states, 3 outputs, 4 forces, stable): the arithmetic is that of
the bench's filter, the values do not matter. Run as
``python -m bench_suite.plain_loop plant|controller RATE SECONDS PORT [rt]`` (``loop_bench``
does, also with ``rt``: the same script under SCHED_FIFO, ``plain_rt``).
"""

from __future__ import annotations

import json
import sys
import time
from array import array
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IMU = ("IMU_X", "IMU_Y", "IMU_Z")
# This baseline imports nothing of ours (it is the newcomer's script): frame names as written.
ACTUATORS = tuple(f"ACT_{c}" for c in ("FL", "FR", "RL", "RR"))
N_STATES = 14


def _table() -> list[int]:
    out = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out.append(crc)
    return out


TABLE = _table()


def crc8(data_id: int, payload: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 over the data ID (low byte first) and ``payload[1:]``."""
    crc = 0xFF
    for b in (data_id & 0xFF, data_id >> 8, *payload[1:]):
        crc = TABLE[crc ^ b]
    return crc ^ 0xFF


def _db() -> tuple[Any, dict[str, Any], dict[str, int]]:
    db: Any = cantools.database.load_file(str(ROOT / "dbc" / "suspension.dbc"))
    msgs = {m.name: m for m in db.messages if m.name in IMU + ACTUATORS}
    ids = {n: int(m.dbc.attributes["E2EDataID"].value) for n, m in msgs.items()}
    return db, msgs, ids


def _encode(msg: Any, data_id: int, counter: int, signals: dict[str, float]) -> can.Message:
    data = bytearray(msg.encode({"CRC": 0, "Counter": counter, **signals}))
    data[0] = crc8(data_id, data)
    return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False)


def _pct(xs: array) -> dict[str, float]:
    s = sorted(xs)
    if not s:
        return {"p50": float("nan"), "p99": float("nan"), "n": 0}
    return {"p50": s[len(s) // 2] * 1e6, "p99": s[min(len(s) - 1, int(0.99 * len(s)))] * 1e6,
            "n": len(s)}


def plant(bus: can.BusABC, rate: float, seconds: float) -> dict[str, Any]:
    from bridge.clock import RealTimeClock

    _, msgs, ids = _db()
    act_ids = {msgs[n].frame_id for n in ACTUATORS}
    clock, rtt = RealTimeClock(rate), array("d")
    sent_at: dict[int, float] = {}
    answers: dict[int, int] = {}
    counter = 0

    def poll(timeout: float) -> None:
        m = bus.recv(timeout)
        while m is not None:
            if m.arbitration_id in act_ids:
                seq = msgs[ACTUATORS[m.arbitration_id - 16]].decode(m.data)["ReplySeq"]
                answers[seq] = answers.get(seq, 0) + 1
                if answers[seq] == 4 and seq in sent_at:
                    rtt.append(m.timestamp - sent_at.pop(seq))
            m = bus.recv(0.0)

    clock.start()
    end = time.monotonic() + seconds  # wall time: a starved script still ends on time
    for k in range(int(seconds * rate)):
        if time.monotonic() > end:
            break
        clock.wait(poll)
        seq, t = k & 0xFF, k / rate
        answers[seq] = 0
        for i, (name, acc, rot) in enumerate(zip(IMU, ("AccelX", "AccelY", "AccelZ"),
                                                 ("RollRate", "PitchRate", "YawRate"),
                                                 strict=True)):
            v = 0.1 * np.sin(2 * np.pi * (1 + i) * t)
            bus.send(_encode(msgs[name], ids[name], counter,
                             {"Seq": seq, acc: v + (9.81 if i == 2 else 0.0), rot: v}))
        counter = (counter + 1) & 0x0F
        sent_at[seq] = time.time()
        clock.done()
    return {"clock": clock.summary(), "round_trip_us": _pct(rtt)}


def controller(bus: can.BusABC, seconds: float) -> dict[str, Any]:
    _, msgs, ids = _db()
    by_id = {msgs[n].frame_id: n for n in IMU}
    rng = np.random.default_rng(0)
    A = 0.9 * np.eye(N_STATES) + 0.01 * rng.standard_normal((N_STATES, N_STATES))
    B, C = rng.standard_normal((N_STATES, 4)) * 1e-4, rng.standard_normal((3, N_STATES))
    D, M = rng.standard_normal((3, 4)) * 1e-4, rng.standard_normal((N_STATES, 3)) * 0.01
    K = rng.standard_normal((4, N_STATES)) * 100.0
    x, F = np.zeros(N_STATES), np.zeros(4)
    parts: dict[int, dict[str, dict[str, float]]] = {}
    lat, bad, counter = array("d"), 0, 0
    end = time.monotonic() + seconds + 3.0
    while time.monotonic() < end:
        m = bus.recv(0.1)
        if m is None or m.arbitration_id not in by_id:
            continue
        t0 = time.perf_counter()
        name = by_id[m.arbitration_id]
        if m.data[0] != crc8(ids[name], m.data):
            bad += 1
            continue
        sig = msgs[name].decode(m.data)
        seq = int(sig["Seq"])
        part = parts.setdefault(seq, {})
        part[name] = sig
        if len(part) < 3:
            continue
        del parts[seq]
        y = np.array([part["IMU_Z"]["AccelZ"], part["IMU_Y"]["PitchRate"],
                      part["IMU_X"]["RollRate"]])
        x = x + M @ (y - C @ x - D @ F)  # Kalman update, then predict with the applied force
        x = A @ x + B @ F
        F = np.clip(-K @ x, -5000.0, 5000.0)
        for i, n in enumerate(ACTUATORS):
            bus.send(_encode(msgs[n], ids[n], counter,
                             {"ReplySeq": seq, "Force": float(F[i]), "Mode": 1}))
        counter = (counter + 1) & 0x0F
        lat.append(time.perf_counter() - t0)
        if len(parts) > 8:
            parts.clear()
    return {"send_us": _pct(lat), "crc_errors": bad}


def main(argv: list[str]) -> int:
    """``ROLE RATE SECONDS PORT [rt]``: ``rt`` runs the role under SCHED_FIFO where allowed
    (``loop_bench``'s ``plain_rt``, to tell the script's cost from a loaded host's)."""
    from bridge.bus import open_bus
    from bridge.replay import realtime

    role, rate, seconds, port = argv[0], float(argv[1]), float(argv[2]), int(argv[3])
    bus = open_bus("udp_multicast", port=port)
    try:
        with realtime(argv[4:] == ["rt"]) as rt:
            out = plant(bus, rate, seconds) if role == "plant" else controller(bus, seconds)
    finally:
        bus.shutdown()
    out["sched_fifo"] = rt
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
