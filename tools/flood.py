"""A flooding rogue for the fault tests and ``bench faults``: random 8-byte frames on given IDs.

``python -m tools.flood --port P --rate HZ --ids 0x100,0x18 --seconds S --seed N`` sends ``HZ``
frames a second (round robin over the IDs, random payloads from ``seed``) on the
``udp_multicast`` bus of port ``P`` until ``S`` seconds passed or SIGTERM/SIGINT; it prints
``flooding`` once its bus is open and at the end ``{"sent": n, "seconds": s}`` on stdout (fewer
than ``HZ * s`` when the host gave it no CPU). 8 kHz is what classic CAN at 1 Mbit/s carries of
8-byte frames (~120 us each). The payloads are random, so about one frame in 256 passes a CRC-8
by chance: the nodes must drop the rest early and bound what a lucky one can do.

Written by hand: a paced send loop of python-can, a dozen lines.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import signal
import sys
import time

import can

from bridge.bus import open_bus

BATCH_S = 0.001  # frames go out in 1 ms batches (a sleep per frame cannot pace 8 kHz)
CATCH_UP_S = 0.005  # a late batch catches up at most 5 ms of slots (what the bus carries then)


def flood(bus: can.BusABC, rate_hz: float, ids: list[int], seconds: float, seed: int,
          stop: list[bool]) -> int:
    """Send random frames on ``ids`` at ``rate_hz`` for ``seconds`` (or until ``stop[0]``);
    returns the number sent. A slot missed while this process had no CPU is skipped, not sent
    in a burst afterwards: a real bus never carries more than ``rate_hz``."""
    rng = random.Random(seed)
    burst = max(1, math.ceil(rate_hz * CATCH_UP_S))
    t0 = time.perf_counter()
    sent = slots = 0
    while not stop[0]:
        now = time.perf_counter() - t0
        if now >= seconds:
            break
        due = int(now * rate_hz) + 1
        for _ in range(min(due - slots, burst)):
            bus.send(can.Message(arbitration_id=ids[sent % len(ids)], is_extended_id=False,
                                 data=rng.randbytes(8)))
            sent += 1
        slots = due
        time.sleep(BATCH_S)
    return sent


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.flood", description=__doc__)
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--rate", type=float, default=8000.0, metavar="HZ")
    p.add_argument("--ids", required=True, metavar="ID,ID,...")
    p.add_argument("--seconds", type=float, default=3600.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    try:
        ids = [int(x, 0) for x in args.ids.split(",")]
    except ValueError:
        print(f"--ids {args.ids!r}: expected CAN IDs separated by commas (0x100,24)",
              file=sys.stderr)
        return 2
    if not ids or not all(0 <= i <= 0x7FF for i in ids) or not args.rate > 0:
        print(f"--ids {args.ids!r} --rate {args.rate}: expected 11-bit IDs and a rate > 0 Hz",
              file=sys.stderr)
        return 2
    stop = [False]

    def _stop(*_: object) -> None:
        stop[0] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    bus = open_bus("udp_multicast", port=args.port)
    print("flooding", flush=True)  # a caller may wait for this line
    t0 = time.perf_counter()
    try:
        sent = flood(bus, args.rate, ids, args.seconds, args.seed, stop)
    finally:
        bus.shutdown()
    print(json.dumps({"sent": sent, "seconds": round(time.perf_counter() - t0, 3)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
