"""The soak's analysis functions on synthetic seeded data (no processes, no timing)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from bench_suite import soak_analysis as sa


def _rss(slope_mb_per_h: float, seconds: float = 1800.0, seed: int = 1) -> tuple[
        np.ndarray, np.ndarray]:
    """RSS samples at 1 Hz: 200 MB, a warm-up rise, a 30 s sawtooth of 10 MB, noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0)
    rss = (200.0 + 40.0 * (1 - np.exp(-t / 20.0)) + 10.0 * (t % 30.0) / 30.0
           + slope_mb_per_h * t / 3600.0 + rng.normal(0.0, 0.5, t.size))
    return t, rss


def test_slope_finds_a_leak_and_calls_a_flat_run_flat() -> None:
    t, flat = _rss(0.0)
    _, leak = _rss(100.0)
    s_flat = sa.slope_per_hour(t, flat, sa.warmup_s(1800))
    s_leak = sa.slope_per_hour(t, leak, sa.warmup_s(1800))
    assert s_flat is not None and abs(s_flat) < 2.0
    assert s_leak is not None and s_leak == pytest.approx(100.0, abs=3.0)
    v = sa.verdict({"plant": s_flat}, {"plant": 1.0}, {"plant": 1.0}, {"plant": 0},
                   {"plant": 0.0})
    assert v["memory_flat"] and v["passed"]
    v = sa.verdict({"plant": s_leak}, {"plant": 1.0}, {"plant": 1.0}, {"plant": 0},
                   {"plant": 0.0})
    assert not v["memory_flat"] and not v["passed"]


def test_slope_needs_samples_after_the_warmup() -> None:
    assert sa.slope_per_hour([0.0, 1.0, 2.0], [1.0, 2.0, 3.0], warmup_s=5.0) is None
    assert not sa.verdict({"plant": None}, {}, {}, {}, {})["memory_flat"]


def test_verdict_fails_each_check_on_its_own() -> None:
    ok = ({"p": 0.0}, {"p": 1.1}, {"p": 1.0}, {"p": 0}, {"p": 0.5})
    assert sa.verdict(*ok)["passed"]
    for i, bad, key in [(1, {"p": 2.0}, "latency_no_growth"),
                        (2, {"p": 1.5}, "log_bytes_per_record_stable"),
                        (3, {"p": 3}, "no_frames_lost_from_logs"),
                        (4, {"p": 60.0}, "log_kept_up")]:
        args = list(ok)
        args[i] = bad
        v = sa.verdict(*args)  # type: ignore[arg-type]
        assert not v[key] and not v["passed"], key


def test_windowed_percentiles_and_growth_ratio() -> None:
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(0, 300, 30_000))
    lat = np.where(t < 240, 500e-6, 1500e-6) + rng.normal(0, 20e-6, t.size)  # last minute 3x
    w = sa.windowed(t, lat, 60.0, 300.0)
    assert len(w.count) == 5 and sum(w.count) == t.size
    assert w.p50_us[0] == pytest.approx(500, abs=10) and w.p50_us[4] == pytest.approx(1500, abs=10)
    assert sa.first_last_ratio(w.p99_us) == pytest.approx(3.0, rel=0.1)
    assert sa.first_last_ratio([None, 2.0]) is None
    assert sa.counts_per_window([0.5, 61, 62, 299.9, 300.0], 60.0, 300.0) == [1, 2, 0, 0, 2]


def test_lateness_rebuilds_the_schedule_across_tests_and_slips() -> None:
    dt = 1e-3
    rng = np.random.default_rng(3)
    k = np.concatenate([np.arange(1000), np.arange(500)])  # two road tests
    base = np.concatenate([10.0 + np.arange(1000) * dt, 20.0 + np.arange(500) * dt])
    work = rng.uniform(50e-6, 200e-6, k.size)
    work[100:103] = [1.5e-3, 2.5e-3, 1.2e-3]  # three misses (ended after the next start)
    work[1200] = 3e-3
    t = base + work
    t[700:1000] += 0.2  # a stall of 200 ticks: the clock re-anchors
    late = sa.lateness(t, k, dt)
    assert (late >= 0).all()
    misses = np.nonzero(late > dt)[0]
    assert {100, 101, 102, 700, 1200} <= set(misses.tolist())
    assert misses.size == 5  # after the re-anchor the schedule follows the stall
    assert late[0] == 0.0 and late[1000] == 0.0  # each test starts its own schedule


def test_log_lag_and_bytes_per_record() -> None:
    rec_t = np.linspace(0, 100, 100_001)
    st = np.arange(0.0, 101.0, 1.0)
    kept_up = np.minimum(st / 100.0, 1.0) * 6_000_000
    behind = np.minimum(np.maximum(st - 20.0, 0) / 100.0, 1.0) * 6_000_000  # 20 s late
    assert sa.log_lag_s(st, kept_up, rec_t, 6_000_000).max() < 0.01
    lag = sa.log_lag_s(st, behind, rec_t, 6_000_000)
    assert lag[50] == pytest.approx(20.0, abs=0.1)
    chunk_t = np.arange(0.0, 100.0, 0.5)
    bpr = sa.bytes_per_record_windows(chunk_t, np.full(chunk_t.size, 30_000), rec_t, 20.0, 100.0)
    assert bpr == pytest.approx([60.0] * 5, rel=1e-3)
    assert sa.first_last_ratio(bpr) == pytest.approx(1.0, rel=1e-3)


def test_read_rss_of_this_process() -> None:
    if not os.path.exists(f"/proc/{os.getpid()}/status"):
        pytest.skip("no /proc here")
    mb = sa.read_rss_mb(os.getpid())
    assert mb is not None and 5 < mb < 10_000
    assert sa.read_rss_mb(2**22 + 12345) is None


def test_cpu_shares_steal_and_rss_parts_from_cumulative_samples() -> None:
    t = [0.0, 1.0, 2.0, 3.0, 4.0]
    # a main thread on CPU 0.5 s and waiting 0.1 s a second; None before the process appeared
    cpu = [None, [10.0, 1.0], [10.5, 1.1], [11.0, 1.2], [11.5, 1.3]]
    assert sa.cpu_shares(t, cpu) == {"run_pct": 50.0, "wait_pct": 10.0}
    assert sa.cpu_shares(t, [None, None, None, None, [1.0, 0.0]]) is None
    steal = [5.0 + 0.002 * k for k in range(5)]  # 2 ms of steal a second
    assert sa.steal_pct(t, steal) == pytest.approx(0.2)
    assert sa.steal_pct([0.0], [0.0]) is None
    rng = np.random.default_rng(3)
    ts = np.arange(0.0, 3600.0, 10.0)
    rows = [{"t": float(x), "heap": 5.0 + 4.0 * x / 3600 + rng.normal(0, 0.01), "anon": 12.0,
             "file": 15.0} for x in ts]
    parts = sa.rss_parts(rows, warm=120.0)
    assert parts["heap"]["slope_mb_per_hour"] == pytest.approx(4.0, abs=0.1)
    assert parts["anon"]["slope_mb_per_hour"] == pytest.approx(0.0, abs=1e-9)
    assert parts["file"]["first_mb"] == 15.0
    assert sa.rss_parts([], warm=120.0)["heap"] == {"first_mb": None, "last_mb": None,
                                                    "slope_mb_per_hour": None}
