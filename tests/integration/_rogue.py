"""A rogue node on the udp bus, a real process (``python _rogue.py MODE PORT [FILE]``).

Modes: ``act`` sends, after each ACT_* frame it hears, the same frame with counter + 1, a good
CRC and 5 kN (the issue's first finding); ``plane`` forges PLANT_Status (Tick 0, SimTime 0),
BENCH_Command start_campaign and POST_* frames; ``record FILE`` keeps the ACT_* and AUTH_CTRL
frames it hears; ``replay FILE`` sends them again, one ACT group per IMU sample. Runs until
killed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import can

from bridge import e2e
from bridge.bus import NodeBus, open_bus
from bridge.codec import Codec
from bridge.protocol import ACT, POST, BenchCommand, PlantMode


def main(mode: str, port: int, path: str | None) -> None:
    bus = NodeBus(open_bus("udp_multicast", port=port), (), echoes=True)
    ctrl, plant, rig = Codec(node="CONTROLLER"), Codec(node="PLANT"), Codec(node="RIG")
    act_ids = {ctrl.frame_id(n): n for n in ACT}
    kept: list[list[object]] = []
    replay = json.loads(Path(path).read_text()) if mode == "replay" and path else []
    n_imu = 0
    try:
        while True:
            msg = bus.recv(0.5)
            if msg is None:
                continue
            fid = msg.arbitration_id
            if mode == "act" and fid in act_ids:
                data = bytearray(msg.data)
                data[1] = (data[1] & 0xF0) | ((data[1] + 1) & 0x0F)
                raw = int.from_bytes(data, "little")
                raw = (raw & ~(0xFFFF << 20)) | ((5000 * 4) << 20)  # Force 5 kN
                data = bytearray(raw.to_bytes(8, "little"))
                data[0] = e2e.e2e_crc(data, ctrl._entry(act_ids[fid]).state)
                bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
            elif mode == "record" and (fid in act_ids or fid == 0x24):
                kept.append([fid, bytes(msg.data).hex()])
                if len(kept) % 500 == 0 and path:
                    Path(path).write_text(json.dumps(kept))
            elif fid == 0x1A:  # IMU_Z: one sample
                n_imu += 1
                if mode == "plane" and n_imu % 10 == 0:
                    bus.send(plant.encode("PLANT_Status", {
                        "Mode": PlantMode.road_test, "FaultFlags": 0, "DeadlineMisses": 0,
                        "Tick": 0, "SimTime": 0.0}))
                    for name in POST:
                        bus.send(ctrl.encode(name, {"ReplySeq": 0, "Disp": 0.0, "Vel": 0.5}))
                if mode == "plane" and n_imu % 500 == 0:
                    bus.send(rig.encode("BENCH_Command", {
                        "Command": BenchCommand.start_campaign, "RoadId": 0, "Speed": 0,
                        "Duration": 0, "Seed": 0, "ControllerMode": 0}))
                if mode == "replay" and replay:
                    for _ in range(5):
                        fid2, hexdata = replay.pop(0)
                        bus.send(can.Message(arbitration_id=int(fid2),  # type: ignore[call-overload]
                                             data=bytes.fromhex(str(hexdata)),
                                             is_extended_id=False))
                        replay.append([fid2, hexdata])
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else None)
