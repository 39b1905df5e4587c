"""Replay timing error on the host-local udp bus at 1x: median / p99 / max [us].

``scripts/hostlocal .venv/bin/python -m bench_suite.replay_bench`` (or ``make bench``) ->
``bench/results/replay.json``. Goal: median < 100 us, p99 < 1 ms. A 2 kHz log of 4,000 frames is
replayed while a receiver in another process drains the traffic (in the same process its thread
would take the GIL for up to the 5 ms switch interval and delay sends); also reported: sleep-only
pacing (``spin_s=0``) for comparison and the as-fast-as-possible rate.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import can

from bench_suite import write_result
from bridge.logs import write_frames
from bridge.replay import pace, realtime, replay, schedule

CHANNEL = "239.74.163.2"
RECEIVER = f"""
import can
bus = can.Bus(interface="udp_multicast", channel="{CHANNEL}", hop_limit=0)
print("ready", flush=True)
n = 0
while bus.recv(3.0) is not None:
    n += 1
print(n, flush=True)
bus.shutdown()
"""


def _bus() -> can.BusABC:
    return can.Bus(interface="udp_multicast", channel=CHANNEL, hop_limit=0)


def run() -> dict[str, Any]:
    n, rate = 4000, 2000.0
    frames = [can.Message(timestamp=k / rate, arbitration_id=0x100 + k % 8,
                          data=k.to_bytes(4, "little")) for k in range(n)]
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "r.blf"
        write_frames(log, frames)
        rx = subprocess.Popen([sys.executable, "-c", RECEIVER], stdout=subprocess.PIPE, text=True)
        assert rx.stdout is not None
        rx.stdout.readline()
        tx = _bus()
        try:
            spin = replay(str(log), tx)
            time.sleep(0.2)
            spin_rt = replay(str(log), tx, rt=True)
            with realtime() as rt_ok:
                pass
            time.sleep(0.2)
            sleep_only = pace(schedule(frames), tx.send, spin_s=0.0)
            time.sleep(0.2)
            fast = replay(str(log), tx, max_speed=True)
        finally:
            tx.shutdown()
        got = int(rx.communicate(timeout=30)[0].strip() or 0)
    return {
        "frames": n,
        "rate_hz": rate,
        "spin_1x": spin.summary(),
        "spin_1x_sched_fifo": spin_rt.summary(),
        "sched_fifo_granted": rt_ok,
        "sleep_only_1x": sleep_only.summary(),
        "max_speed_frames_per_s": fast.sent / fast.duration_s if fast.duration_s else None,
        "received_by_other_process": got,
        "goal": {"median_us": 100, "p99_us": 1000},
    }


if __name__ == "__main__":
    import json

    res = run()
    print(json.dumps(res, indent=2))
    print(write_result("replay", res))
