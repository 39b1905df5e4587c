"""My ECU in Python: the CONTROLLER side of ``dbc/suspension.dbc`` with python-can and cantools
only (nothing of the bench is imported), to show the bus contract is all a device needs.

It answers the IMU samples (``IMU_X``, ``IMU_Y``, ``IMU_Z`` of one ``Seq``) with the four
``ACT_*`` frames (``ReplySeq = Seq``), forces from a pitch and roll rate damper: after reading
all that is queued, only the newest complete sample (a sample it fell behind on gets no answer:
the plant uses an answer only to one of its last few samples); honours
``BENCH_Command.ControllerMode`` (a passive road test: zero force, ``Mode`` passive); sends
``CTRL_Status`` (phase ``closed_loop``) at 10 Hz. Every frame carries the DBC's E2E protection:
CRC-8/SAE-J1850 (polynomial 0x1D, init and final XOR 0xFF) over the message's ``E2EDataID``
(low byte first) and payload bytes 1..7 in byte 0, a 4-bit alive counter in byte 1; received
frames with a wrong CRC are dropped.

Run it against the bench's plant: ``bench run --dut controller`` in one shell, and
``python examples/my_ecu.py -i udp_multicast --port 43113`` (or ``-i socketcan -c vcan0``) in
another; ``--realtime`` (SCHED_FIFO) keeps a loaded host from starving it of the CPU between two
ticks. Stop with Ctrl-C.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

import can
import cantools

DBC = Path(__file__).resolve().parents[1] / "dbc" / "suspension.dbc"
ACT = ("ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR")
A, B, W = 1.524, 1.156, 0.725  # my vehicle: CG to axles and half track, m
GAIN = 3000.0  # N s/m of corner velocity from pitch and roll rates
LIMIT = 3000.0  # N


def _table() -> list[int]:
    out = []
    for crc in range(256):
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        out.append(crc)
    return out


TABLE = _table()


def crc8(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc = TABLE[crc ^ byte]
    return crc ^ 0xFF


class Ecu:
    def __init__(self, bus: can.BusABC, db: cantools.database.can.Database) -> None:
        self.bus, self.db = bus, db
        wanted = ("IMU_X", "IMU_Y", "IMU_Z", "BENCH_Command")  # what this ECU listens to
        self.ids = {m.frame_id: m for m in db.messages if m.name in wanted}
        self.counter: dict[str, int] = {}
        self.parts: dict[int, dict[str, float]] = {}
        self.active, self.answered = True, 0
        self.newest: tuple[int, float, float] | None = None  # (Seq, pitch rate, roll rate)

    def data_id(self, message: cantools.database.can.Message) -> int:
        return int(message.dbc.attributes["E2EDataID"].value)

    def send(self, name: str, signals: dict[str, object]) -> None:
        m = self.db.get_message_by_name(name)
        count = self.counter.get(name, 0)
        self.counter[name] = (count + 1) % 16
        data = bytearray(m.encode({"CRC": 0, "Counter": count, **signals}, strict=False))
        did = self.data_id(m)
        data[0] = crc8(bytes([did & 0xFF, did >> 8]) + bytes(data[1:]))
        self.bus.send(can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False))

    def handle(self, msg: can.Message) -> None:
        m = self.ids.get(msg.arbitration_id)
        if m is None or msg.is_error_frame or len(msg.data) != m.length:
            return
        did = self.data_id(m)
        if msg.data[0] != crc8(bytes([did & 0xFF, did >> 8]) + bytes(msg.data[1:])):
            return  # E2E error: as if the frame never came
        sig = m.decode(msg.data, decode_choices=False)
        if m.name == "BENCH_Command" and sig["Command"] == 1:  # start_road_test
            self.active = bool(sig["ControllerMode"])
        elif m.name.startswith("IMU_"):
            part = self.parts.setdefault(int(sig["Seq"]), {})
            part.update(sig)
            if {"PitchRate", "RollRate", "AccelZ"} <= set(part):
                del self.parts[int(sig["Seq"])]
                self.newest = (int(sig["Seq"]), part["PitchRate"], part["RollRate"])
            elif len(self.parts) > 8:
                self.parts.clear()

    def answer_newest(self) -> None:
        """Answer the newest complete sample; older ones it fell behind on get no answer."""
        if self.newest is not None:
            self.answer(*self.newest)
            self.newest = None

    def answer(self, seq: int, q: float, p: float) -> None:
        corner = (-A * q + W * p, -A * q - W * p, B * q + W * p, B * q - W * p)
        for name, v in zip(ACT, corner, strict=True):
            force = max(-LIMIT, min(LIMIT, -GAIN * v)) if self.active else 0.0
            self.send(name, {"ReplySeq": seq, "Force": force, "Mode": int(self.active)})
        self.answered += 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-i", "--interface", default="udp_multicast")
    ap.add_argument("-c", "--channel", default=None, help="e.g. vcan0 (default for udp: the "
                    "bench's group 239.74.163.2)")
    ap.add_argument("--port", type=int, default=43113, help="udp_multicast port")
    ap.add_argument("--duration", type=float, default=None, help="stop after this many s")
    ap.add_argument("--realtime", action="store_true", help="run under SCHED_FIFO (Linux, "
                    "root or CAP_SYS_NICE), as an ECU has a CPU of its own")
    args = ap.parse_args()
    if args.realtime:
        try:  # the priority of the bench's nodes (bench sim --realtime)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        except (AttributeError, OSError) as exc:
            print(f"my_ecu: --realtime refused ({exc}): normal priority", file=sys.stderr)
    kw: dict[str, object] = {"interface": args.interface}
    if args.interface == "udp_multicast":
        kw.update(channel=args.channel or "239.74.163.2", port=args.port, hop_limit=0)
    else:
        kw["channel"] = args.channel
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    db = cantools.database.load_file(str(DBC))
    with can.Bus(**kw) as bus:
        ecu = Ecu(bus, db)
        end = None if args.duration is None else time.monotonic() + args.duration
        next_status = 0.0
        while not stop and (end is None or time.monotonic() < end):
            msgs = [bus.recv(0.01)]  # then what else is queued, 16 frames at most
            while msgs[-1] is not None and len(msgs) < 16:
                msgs.append(bus.recv(0))
            for msg in msgs:
                if msg is not None:
                    ecu.handle(msg)
            ecu.answer_newest()  # only the newest complete sample
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + 0.1
                ecu.send("CTRL_Status", {"Phase": "closed_loop", "Channel": 0, "Progress": 100,
                                         "FaultFlags": 0})
    print(f"my_ecu: answered {ecu.answered} samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
