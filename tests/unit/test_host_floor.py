"""The host-floor benchmark: one sleeper per CPU, its lateness counted."""

from __future__ import annotations

import os

from bench_suite.host_floor_bench import OVER_MS, measure


def test_every_cpu_reports_its_wakeups_and_their_lateness() -> None:
    out = measure(0.3, period_s=1e-3)
    cpus = sorted(os.sched_getaffinity(0))
    assert [c["cpu"] for c in out["cpus"]] == cpus
    for c in out["cpus"]:
        assert 0 < c["wakeups"] <= 301  # one per period, fewer after a long stall
        lat = c["late_us"]
        assert 0 <= lat["p50"] <= lat["p99"] <= lat["max"] and lat["n"] == c["wakeups"]
        counts = [c[f"over_{ms}ms"] for ms in OVER_MS]
        assert counts == sorted(counts, reverse=True) and counts[0] <= c["wakeups"]
        assert c["over_3ms_per_min"] == c["over_3ms"] / (0.3 / 60.0)
