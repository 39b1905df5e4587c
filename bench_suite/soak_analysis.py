"""The numbers and the verdict of the soak (:mod:`bench_suite.soak_bench`), as pure functions.

Memory: least-squares slope of RSS against time after a warm-up, MB/hour. Latency: percentiles
per window, and the p99 of the last window over the first; tick lateness rebuilt from the
plant's tick times. Log: file bytes per record per window (from the finished file's chunks),
frames in the log against the nodes' counts, and how far the file lagged behind the loop.
Tested on synthetic seeded data by ``tests/unit/test_soak_analysis.py``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

#: memory is flat when its slope after warm-up is below this, MB/hour. 10 MB/h at 1 kHz is
#: 2.8 bytes a tick: any per-tick leak shows; the road-test trace sawtooth (freed at every new
#: test) averages out over many tests
FLAT_MB_PER_HOUR = 10.0
#: latency has not grown when the last window's p99 is at most this times the first window's
P99_GROWTH_MAX = 1.5
#: the log grows as expected when bytes per record stay within this factor of the first window
LOG_BYTES_TOLERANCE = 1.25
#: the log kept up when, at the end of the run, the file was at most this far behind, s
LOG_LAG_MAX_S = 5.0


def read_rss_mb(pid: int) -> float | None:
    """Resident set size of process ``pid`` from ``/proc/PID/status`` (MB), None if gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0  # kB -> MB
    except (OSError, ValueError):
        return None
    return None


def child_pids(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from ``/proc/*/stat``; a node's MCAP writer)."""
    out = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", encoding="ascii", errors="replace") as f:
                stat = f.read()
        except OSError:
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses
        if int(stat[stat.rindex(")") + 2:].split()[1]) == pid:
            out.append(int(entry.name))
    return sorted(out)


def slope_per_hour(t_s: Sequence[float], y: Sequence[float], warmup_s: float) -> float | None:
    """Least-squares slope of ``y`` against ``t_s`` [s] after ``warmup_s``, per hour.

    None with fewer than 3 samples after the warm-up (no slope to speak of).
    """
    t, v = np.asarray(t_s, float), np.asarray(y, float)
    keep = (t >= warmup_s) & np.isfinite(v)
    if keep.sum() < 3 or np.ptp(t[keep]) <= 0:
        return None
    slope = np.polyfit(t[keep], v[keep], 1)[0]
    return float(slope * 3600.0)


def cpu_shares(t: list[float], cpu: list[list[float] | None]) -> dict[str, float] | None:
    """Mean share of a core on CPU and waiting for one, first sample to last, percent."""
    got = [(ti, c) for ti, c in zip(t, cpu, strict=True) if c is not None]
    if len(got) < 2 or got[-1][0] <= got[0][0]:
        return None
    dt = got[-1][0] - got[0][0]
    return {"run_pct": round(100 * (got[-1][1][0] - got[0][1][0]) / dt, 1),
            "wait_pct": round(100 * (got[-1][1][1] - got[0][1][1]) / dt, 1)}


def rss_parts(rows: list[dict[str, float]], warm: float) -> dict[str, Any]:
    """A writer's RSS by part: first, last and slope after warm-up, MB and MB/h. ``heap`` is
    glibc's main arena; ``anon`` Python's object arenas, large blocks and threads' glibc arenas;
    ``file`` the mapped code."""
    out: dict[str, Any] = {}
    for part in ("heap", "anon", "file"):
        t, y = [r["t"] for r in rows], [r[part] for r in rows]
        slope = slope_per_hour(t, y, warm)
        out[part] = {"first_mb": round(y[0], 2) if y else None,
                     "last_mb": round(y[-1], 2) if y else None,
                     "slope_mb_per_hour": None if slope is None else round(slope, 2)}
    return out


def steal_pct(t: list[float], steal_s: list[float]) -> float | None:
    """Steal over the run, percent of one core, from cumulative steal seconds (all CPUs)."""
    if len(steal_s) < 2 or t[-1] <= t[0]:
        return None
    return round(100 * (steal_s[-1] - steal_s[0]) / (t[-1] - t[0]), 2)


def warmup_s(duration_s: float) -> float:
    """Warm-up excluded from the memory fit: a quarter of the run, at most 120 s."""
    return min(120.0, 0.25 * duration_s)


def window_s(duration_s: float) -> float:
    """Width of a latency/miss window: a minute, or a fifth of a run shorter than 5 minutes."""
    return 60.0 if duration_s >= 300.0 else max(1.0, duration_s / 5.0)


def lateness(tick_t: Sequence[float], ticks: Sequence[int], dt: float,
             max_lag: int = 50) -> np.ndarray:
    """Per tick: how late its work ended after its scheduled start, s (a miss: > ``dt``).

    ``tick_t`` are the times the plant's ticks ended (its ``/plant/truth`` records), ``ticks``
    their tick numbers, which restart at every road test. The schedule is rebuilt as
    :class:`bridge.clock.RealTimeClock` keeps it: absolute deadlines ``t0 + k dt``, re-anchored
    when a tick is more than ``max_lag`` ticks behind. ``t0`` starts at the first tick of each
    test and moves down when a tick ends before its assumed start (the first was late).
    """
    t, k = np.asarray(tick_t, float), np.asarray(ticks, float)
    out = np.zeros_like(t)
    offset = 0.0
    for i in range(t.size):
        if i == 0 or k[i] <= k[i - 1]:  # a new road test: a new schedule
            offset = t[i] - k[i] * dt
        late = t[i] - (offset + k[i] * dt)
        if late < 0:
            offset += late
            late = 0.0
        elif late > max_lag * dt:  # the clock re-anchors at now
            offset += late
        out[i] = late
    return out


def log_lag_s(size_t_s: Sequence[float], sizes: Sequence[int], record_t_s: Sequence[float],
              final_size: int) -> np.ndarray:
    """How far the log file was behind the records' times at each size sample, s.

    The records written by a sample are estimated as the file's share of its final size times
    the records in it (records are written in time order, chunks of similar size).
    """
    st, sz = np.asarray(size_t_s, float), np.asarray(sizes, float)
    rt = np.sort(np.asarray(record_t_s, float))
    if rt.size == 0 or final_size <= 0:
        return np.zeros_like(st)
    logged = np.searchsorted(rt, st, side="right")  # records due by each sample
    written = np.minimum(np.floor(sz / final_size * rt.size).astype(int), rt.size - 1)
    behind = logged > written + 1
    lag = np.where(behind, st - rt[written], 0.0)
    return np.maximum(lag, 0.0)


def bytes_per_record_windows(chunk_t_s: Sequence[float], chunk_bytes: Sequence[int],
                             record_t_s: Sequence[float], width_s: float,
                             duration_s: float) -> list[float | None]:
    """File bytes per record in each window, from the finished file's chunks.

    A chunk belongs to the window of its first record's time; a window's records are those
    whose times fall in it.
    """
    n = max(1, math.ceil(duration_s / width_s - 1e-9))
    ct, cb = np.asarray(chunk_t_s, float), np.asarray(chunk_bytes, float)
    cidx = np.clip((ct // width_s).astype(int), 0, n - 1)
    per_bytes = np.bincount(cidx, weights=cb, minlength=n)[:n]
    records = counts_per_window(record_t_s, width_s, duration_s)
    return [round(float(b / r), 2) if r else None for b, r in zip(per_bytes, records,
                                                                   strict=True)]


@dataclass
class Windowed:
    """Per-window latency percentiles [us] and counts of one series of (time, value) pairs."""

    start_s: list[float]
    count: list[int]
    p50_us: list[float | None]
    p99_us: list[float | None]
    max_us: list[float | None]

    def as_dict(self) -> dict[str, Any]:
        return {"start_s": self.start_s, "count": self.count, "p50_us": self.p50_us,
                "p99_us": self.p99_us, "max_us": self.max_us}


def windowed(t_s: Sequence[float], value_s: Sequence[float], width_s: float,
             duration_s: float) -> Windowed:
    """Percentiles of ``value_s`` [s] in windows of ``width_s`` over ``[0, duration_s)``."""
    t, v = np.asarray(t_s, float), np.asarray(value_s, float) * 1e6
    n = max(1, math.ceil(duration_s / width_s - 1e-9))
    idx = np.clip((t // width_s).astype(int), 0, n - 1) if t.size else np.zeros(0, int)
    out = Windowed([], [], [], [], [])
    for k in range(n):
        w = v[idx == k]
        out.start_s.append(round(k * width_s, 3))
        out.count.append(int(w.size))
        if w.size:
            p50, p99 = np.percentile(w, (50, 99))
            out.p50_us.append(round(float(p50), 1))
            out.p99_us.append(round(float(p99), 1))
            out.max_us.append(round(float(w.max()), 1))
        else:
            out.p50_us.append(None)
            out.p99_us.append(None)
            out.max_us.append(None)
    return out


def counts_per_window(t_s: Sequence[float], width_s: float, duration_s: float) -> list[int]:
    """How many events at times ``t_s`` [s] fall in each window."""
    n = max(1, math.ceil(duration_s / width_s - 1e-9))
    t = np.asarray(t_s, float)
    idx = np.clip((t // width_s).astype(int), 0, n - 1)
    return [int(c) for c in np.bincount(idx, minlength=n)[:n]]


def first_last_ratio(values: Sequence[float | None]) -> float | None:
    """Last non-empty window's value over the first's (None if fewer than two)."""
    full = [x for x in values if x is not None and x > 0]
    if len(full) < 2:
        return None
    return float(full[-1] / full[0])


def verdict(memory_slopes: dict[str, float | None], p99_ratios: dict[str, float | None],
            log_ratios: dict[str, float | None], lost: dict[str, int],
            log_lag_end_s: dict[str, float]) -> dict[str, Any]:
    """The soak verdict from its figures (the thresholds are in the result)."""
    mem_ok = all(s is not None and s < FLAT_MB_PER_HOUR for s in memory_slopes.values())
    lat_ok = all(r is not None and r <= P99_GROWTH_MAX for r in p99_ratios.values())
    size_ok = all(r is not None and 1 / LOG_BYTES_TOLERANCE <= r <= LOG_BYTES_TOLERANCE
                  for r in log_ratios.values())
    lost_ok = not any(lost.values())
    lag_ok = all(x <= LOG_LAG_MAX_S for x in log_lag_end_s.values())
    return {
        "memory_flat": mem_ok, "latency_no_growth": lat_ok, "log_bytes_per_record_stable":
        size_ok, "no_frames_lost_from_logs": lost_ok, "log_kept_up": lag_ok,
        "passed": mem_ok and lat_ok and size_ok and lost_ok and lag_ok,
        "thresholds": {"memory_slope_mb_per_hour_below": FLAT_MB_PER_HOUR,
                       "p99_last_over_first_at_most": P99_GROWTH_MAX,
                       "log_bytes_per_record_last_over_first_within": LOG_BYTES_TOLERANCE,
                       "log_lag_at_end_s_at_most": LOG_LAG_MAX_S,
                       "frames_lost_from_logs": 0},
    }
