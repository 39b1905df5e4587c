"""One peer of the two-process vcan test (run as a script by test_two_process.py).

It opens a socketcan bus, prints ``ready``, waits for a line on stdin, then sends ``--count``
frames with ID ``--send-id`` paced at ``--rate`` Hz (a 4-byte little-endian counter as data)
while it receives frames with ID ``--recv-id``; at the end it prints one JSON line: the counters
it received, in order, and how long its sending took.

Pacing is relative (at least one period between two frames), so a stall of the whole UML guest
(the host busy with other work) does not turn into a catch-up burst, and the receive buffer is
enlarged (root may exceed rmem_max) to ride out the receiver being scheduled late.
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import threading
import time

import can

from bridge.bus import open_bus

SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux value; Python 3.11 lacks the name

def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--send-id", type=lambda s: int(s, 0), required=True)
    ap.add_argument("--recv-id", type=lambda s: int(s, 0), required=True)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--rate", type=float, required=True)
    ap.add_argument("--grace", type=float, default=30.0, help="s to wait for the last frames")
    a = ap.parse_args()
    bus = open_bus(interface="socketcan", channel=a.channel)
    try:
        sock = bus.socket  # type: ignore[attr-defined]
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, 4 << 20)
        except PermissionError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        print("ready", flush=True)
        sys.stdin.readline()
        sent: dict[str, float] = {}

        def send() -> None:
            t0 = time.monotonic()
            due = t0
            for i in range(a.count):
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                due = max(due, time.monotonic() - 0.5 / a.rate) + 1.0 / a.rate
                bus.send(can.Message(arbitration_id=a.send_id, is_extended_id=False,
                                     data=i.to_bytes(4, "little")))
            sent["duration"] = time.monotonic() - t0

        sender = threading.Thread(target=send)
        sender.start()
        got: list[int] = []
        deadline = time.monotonic() + a.count / a.rate + a.grace
        while len(got) < a.count and time.monotonic() < deadline:
            msg = bus.recv(timeout=0.1)
            if msg is not None and msg.arbitration_id == a.recv_id and not msg.is_extended_id:
                got.append(int.from_bytes(msg.data, "little"))
        sender.join()
        print(json.dumps({"received": got, "send_duration": sent.get("duration")}), flush=True)
    finally:
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
