"""The host's own wake-up latency: the floor under every real-time figure of this machine.

One process per CPU, pinned to it, under SCHED_FIFO 50 where allowed (above the bench's nodes at
10), sleeps to absolute deadlines every ``period_s`` and records how late it wakes, as
``cyclictest`` does. Nothing else runs in it, so its lateness is the host's: the kernel's
preemption model, the idle states, the hypervisor. A 1 kHz loop whose answer may be three ticks
late cannot be more reliable than the count of wake-ups later than 3 ms here.

``python -m bench_suite host_floor`` (``HOST_FLOOR_S`` seconds, default 20), or
:func:`measure` from another benchmark (the loop bench records it beside its ratios).

Written by hand: ``cyclictest`` (rt-tests) is a C tool this machine does not have, and its
figures would have to be parsed from text.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PRIORITY = 50
OVER_MS = (1, 2, 3)


def _sleeper(cpu: int, seconds: float, period_s: float) -> dict[str, Any]:
    """This process: pinned to ``cpu``, FIFO where allowed, lateness of each wake-up."""
    import gc

    from bridge.clock import percentiles_us
    from bridge.replay import realtime

    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})
    late: list[float] = []
    gc.disable()
    pc = time.perf_counter
    with realtime(True, priority=PRIORITY) as fifo:
        t0 = nxt = pc()
        while nxt - t0 < seconds:
            nxt += period_s
            left = nxt - pc()
            if left > 0:
                time.sleep(left)
            now = pc()
            late.append(now - nxt)
            if now - nxt > period_s:  # a long stall: count it once, not as a burst behind it
                nxt = now
    out: dict[str, Any] = {"cpu": cpu, "sched_fifo": fifo, "wakeups": len(late),
                           "late_us": percentiles_us(late, (50, 99, 99.9))}
    minutes = seconds / 60.0
    for ms in OVER_MS:
        n = sum(1 for x in late if x > ms * 1e-3)
        out[f"over_{ms}ms"] = n
        out[f"over_{ms}ms_per_min"] = n / minutes
    return out


def measure(seconds: float = 10.0, period_s: float = 1e-3) -> dict[str, Any]:
    """Every CPU's wake-up lateness, measured at once (one process per CPU).

    Returns
    -------
    dict
        ``cpus``: per CPU ``late_us`` (p50, p99, p99.9, max), ``over_<N>ms`` counts and
        ``over_<N>ms_per_min``; ``seconds``, ``period_s``, the load average before and after.
    """
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [0]
    cmd = [sys.executable, "-m", "bench_suite.host_floor_bench"]
    load0 = os.getloadavg()
    procs = [subprocess.Popen([*cmd, str(c), repr(seconds), repr(period_s)], cwd=ROOT,
                              stdout=subprocess.PIPE, text=True) for c in cpus]
    results = []
    for p in procs:
        text, _ = p.communicate(timeout=seconds + 60)
        if p.returncode != 0:
            raise RuntimeError(f"host_floor: sleeper exited with code {p.returncode}")
        results.append(json.loads(text))
    return {"seconds": seconds, "period_s": period_s, "priority": PRIORITY, "cpus": results,
            "load_avg_start": load0, "load_avg_end": os.getloadavg()}


def run() -> dict[str, Any]:
    result = measure(float(os.environ.get("HOST_FLOOR_S", "20")))
    for c in result["cpus"]:
        lat = c["late_us"]
        print(f"   cpu{c['cpu']}: late p50 {lat['p50']:.0f} p99 {lat['p99']:.0f} "
              f"p99.9 {lat['p99.9']:.0f} max {lat['max']:.0f} us; over 3 ms "
              f"{c['over_3ms_per_min']:.1f}/min", flush=True)
    return result


if __name__ == "__main__":
    if len(sys.argv) != 4:
        print("usage: python -m bench_suite.host_floor_bench CPU SECONDS PERIOD_S",
              file=sys.stderr)
        sys.exit(2)
    print(json.dumps(_sleeper(int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]))))
