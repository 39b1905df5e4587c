"""MCAP logging overhead per frame [us], with and without the crash-safety flush.

``python -m bench_suite.mcap_bench`` (or ``make bench``) -> ``bench/results/mcap.json``.
Frames are logged as fast as the logger takes them, with and without DBC decoding; the
crash-safe case also runs paced at 2 kHz for 2 s so the 0.5 s timed flush really happens.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import can
import cantools

from bench_suite import write_result
from bridge.mcap_log import McapLogger

N = 20_000
DBC = """VERSION ""
NS_ :
BS_:
BU_: PLANT CTRL
BO_ 256 WheelAccel: 8 PLANT
 SG_ AccelFL : 0|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
 SG_ AccelFR : 16|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
 SG_ AccelRL : 32|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
 SG_ AccelRR : 48|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
"""


def _frames(n: int) -> list[can.Message]:
    t0 = time.time()
    return [can.Message(timestamp=t0 + k * 5e-4, arbitration_id=256, is_extended_id=False,
                        data=(k % 65536).to_bytes(2, "little") * 4) for k in range(n)]


def _burst(path: Path, frames: list[can.Message], **kw: Any) -> float:
    """Per-frame cost [us] of logging ``frames`` back to back, median of 3 runs."""
    runs = []
    for _ in range(3):
        with McapLogger(path, **kw) as log:
            t0 = time.perf_counter()
            for m in frames:
                log.on_message_received(m)
            runs.append((time.perf_counter() - t0) / len(frames) * 1e6)
    return statistics.median(runs)


def _paced(path: Path, flush: float | None, rate_hz: float = 2000, seconds: float = 2.0) -> dict:
    """Log at ``rate_hz`` for ``seconds``: cost [us] of each call, timed flushes included."""
    n = int(rate_hz * seconds)
    frames = _frames(n)
    costs = []
    with McapLogger(path, flush_interval=flush) as log:
        start = time.perf_counter()
        for k, m in enumerate(frames):
            while time.perf_counter() < start + k / rate_hz:
                pass
            t0 = time.perf_counter()
            log.on_message_received(m)
            costs.append(time.perf_counter() - t0)
    costs.sort()
    return {"median_us": costs[len(costs) // 2] * 1e6, "p99_us": costs[int(0.99 * n)] * 1e6,
            "max_us": costs[-1] * 1e6, "bytes": path.stat().st_size}


def run() -> dict[str, Any]:
    frames = _frames(N)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "b.mcap"
        dbc = Path(d) / "b.dbc"
        dbc.write_text(DBC)
        db = cantools.database.load_file(str(dbc))
        return {
            "frames": N,
            "burst_us_per_frame": {
                "raw_crash_safe": _burst(p, frames, flush_interval=0.5),
                "raw_no_flush": _burst(p, frames, flush_interval=None),
                "decoded_crash_safe": _burst(p, frames, db=db, flush_interval=0.5),
                "decoded_no_flush": _burst(p, frames, db=db, flush_interval=None),
            },
            "paced_2khz_raw": {
                "crash_safe_0.5s": _paced(p, 0.5),
                "no_flush": _paced(p, None),
            },
        }


if __name__ == "__main__":
    import json

    res = run()
    print(json.dumps(res, indent=2))
    print(write_result("mcap", res))
