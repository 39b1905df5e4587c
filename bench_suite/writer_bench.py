"""MCAP writer memory: a 1 kHz plant's record stream through ``ProcessLog``, faster than real time.

The 30-minute soak (``make soak``) judges a writer's memory in half an hour; this bench replays
the same stream in minutes. A tick holds 3 IMU frames sent, 4 actuator frames received
(verdict ``ok``), a ``/plant/truth`` record of 32 named numbers, and a status frame every 100 ticks
(the mix of a real plant's log). It is played at ``WRITER_BENCH_SPEED`` x real time (default 4)
for ``WRITER_BENCH_S`` simulated seconds (default 600). The node's batch and the writer's flush
are scaled down by the same factor, so a simulated second makes one chunk of the size the soak
writes.

Sampled every 10 simulated seconds: the writer's RSS from ``/proc/PID/smaps``, split into the C
heap, anonymous mappings (pymalloc's arenas, large blocks) and file-backed pages. The slope after
a 120 s warm-up is in MB per simulated hour. Also the writer's CPU time per simulated second
(a tenth to a fifth of a core at 1 kHz). A slope is only meaningful if
the writer kept up (``max_backlog`` a few hundred items).

``python -m bench_suite writer`` -> ``bench/results/writer.json``.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench_suite import soak_analysis as sa
from bench_suite import write_result
from bridge.mcap_proc import FrameView, ProcessLog
from sim.truth import TOPIC as TRUTH_TOPIC
from sim.truth import declare as declare_truth

RATE = 1000.0
SAMPLE_S = 10.0  # simulated
WARMUP_S = 120.0
T0_NS = 1_797_000_000_000_000_000


def smaps_mb(pid: int) -> dict[str, float]:
    """Resident MB of process ``pid``: total and its ``heap``, ``anon`` and ``file`` parts."""
    kb = {"heap": 0, "anon": 0, "file": 0}
    part = "anon"
    with open(f"/proc/{pid}/smaps") as fh:
        for line in fh:
            fields = line.split()
            if "-" in fields[0] and not fields[0].endswith(":"):  # a mapping's header line
                name = fields[5] if len(fields) > 5 else ""
                part = "heap" if name == "[heap]" else ("anon" if not name or name.startswith(
                    "[") else "file")
            elif fields[0] == "Rss:":
                kb[part] += int(fields[1])
    out = {k: v / 1024 for k, v in kb.items()}
    out["rss"] = sum(out.values())
    return out


def cpu_s(pid: int) -> float:
    """User + system CPU time [s] process ``pid`` has used (``/proc/PID/stat``)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _ticks(n: int, seed: int = 8) -> list[list[tuple[Any, ...]]]:
    """``n`` ticks of log items (timestamps filled in when played), seeded."""
    rng = np.random.default_rng(seed)
    frame = FrameView(0.0, 0, False, False, False, False, False, False, 8, b"", None)
    ticks = []
    for k in range(n):
        items: list[tuple[Any, ...]] = []
        for i in (24, 25, 26):
            items.append(("f", frame._replace(arbitration_id=i, data=rng.bytes(8)), "tx", None))
        for i in (16, 17, 18, 19):
            items.append(("f", frame._replace(arbitration_id=i, data=rng.bytes(8)), "rx", "ok"))
        if k % 100 == 0:
            items.append(("f", frame._replace(arbitration_id=256, data=rng.bytes(8)), "tx", None))
        truth = [k, k / RATE, 2, *rng.normal(0, 1e-3, 15).tolist(),
                 *rng.normal(0, 0.2, 4).tolist(), *rng.normal(0, 300, 4).tolist(),
                 *rng.normal(0, 1, 6).tolist()]
        items.append(("w", TRUTH_TOPIC, truth))
        ticks.append(items)
    return ticks


def play(path: Path, *, speed: float, sim_s: float) -> dict[str, Any]:
    """Feed ``sim_s`` simulated seconds of the stream to one writer; its RSS series and slope."""
    ticks = _ticks(1000)
    log = ProcessLog(path, batch_s=0.005 / speed, flush_s=1.0 / speed)
    declare_truth(log)
    pid = log._proc.pid
    series: list[dict[str, float]] = []
    k = 0
    max_backlog = 0
    start = time.monotonic()
    next_sample = 0.0
    try:
        while (sim := (time.monotonic() - start) * speed) < sim_s:
            while k < sim * RATE:
                t_ns = T0_NS + k * 1_000_000
                for item in ticks[k % len(ticks)]:
                    if item[0] == "f":
                        log.log_frame(item[1]._replace(timestamp=t_ns / 1e9), item[2], item[3])
                    else:
                        log.log_row(item[1], item[2], t_ns)
                k += 1
            if sim >= next_sample:
                next_sample += SAMPLE_S
                series.append({"t_s": round(sim, 1), **smaps_mb(pid)})
            max_backlog = max(max_backlog, log.backlog)
            time.sleep(0.001)
        while log.backlog:  # let the writer finish what it was given
            time.sleep(0.01)
        time.sleep(2.0 / speed)
        cpu = cpu_s(pid)
    finally:
        log.close()
    t = [s["t_s"] for s in series]
    slopes = {part: sa.slope_per_hour(t, [s[part] for s in series], WARMUP_S)
              for part in ("rss", "heap", "anon", "file")}
    return {"ticks": k, "max_backlog": max_backlog,
            "writer_cpu_ms_per_sim_s": 1e3 * cpu / (k / RATE),
            "file_mb": path.stat().st_size / 1e6, "rss_mb_first_after_warmup": next(
                (s["rss"] for s in series if s["t_s"] >= WARMUP_S), None),
            "rss_mb_last": series[-1]["rss"], "slope_mb_per_sim_hour": slopes,
            "series": series}


def run() -> dict[str, Any]:
    speed = float(os.environ.get("WRITER_BENCH_SPEED", "4"))
    sim_s = float(os.environ.get("WRITER_BENCH_S", "600"))
    out: dict[str, Any] = {"speed": speed, "sim_s": sim_s, "warmup_s": WARMUP_S}
    with tempfile.TemporaryDirectory() as tmp:
        r = play(Path(tmp) / "writer.mcap", speed=speed, sim_s=sim_s)
    out["writer"] = r
    s = r["slope_mb_per_sim_hour"]
    print(f"   RSS {r['rss_mb_first_after_warmup']:.1f} -> {r['rss_mb_last']:.1f} MB, slope "
          f"{s['rss']:+.1f} MB/h (heap {s['heap']:+.1f}, anon {s['anon']:+.1f}), max backlog "
          f"{r['max_backlog']}, CPU {r['writer_cpu_ms_per_sim_s']:.0f} ms per simulated s",
          flush=True)
    return out


if __name__ == "__main__":
    write_result("writer", run())
