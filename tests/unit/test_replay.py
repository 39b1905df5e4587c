"""Replay pacing on a simulated clock, the schedule, and one replay over a real udp bus."""

from __future__ import annotations

import time
from pathlib import Path

import can
import pytest

from bridge.logs import write_frames
from bridge.replay import pace, parse_ids, replay, schedule
from tools.cli import main


class SimClock:
    """A clock that moves only when slept on, plus 1 us per reading (so spinning ends)."""

    def __init__(self, oversleep: float = 0.0) -> None:
        self.now = 1000.0
        self.oversleep = oversleep
        self.sleeps: list[float] = []

    def clock(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.now += dt + self.oversleep


def _frames(times: list[float], ids: list[int] | None = None) -> list[can.Message]:
    ids = ids or [0x100 + k for k in range(len(times))]
    return [can.Message(timestamp=t, arbitration_id=i, data=[k % 256, k // 256]) for k, (t, i) in
            enumerate(zip(times, ids, strict=True))]


def test_pace_keeps_order_and_timing_on_a_simulated_clock() -> None:
    sim = SimClock(oversleep=50e-6)  # an OS that wakes 50 us late: the spin must absorb it
    times = [5.0, 5.001, 5.0015, 5.010, 5.010, 5.5]
    sent: list[tuple[float, int]] = []
    stats = pace(schedule(_frames(times)), lambda m: sent.append((sim.now, m.arbitration_id)),
                 clock=sim.clock, sleep=sim.sleep)
    assert [i for _, i in sent] == [0x100 + k for k in range(6)]
    start = sent[0][0]
    for (t, _), want in zip(sent, times, strict=True):
        assert t - start == pytest.approx(want - 5.0, abs=20e-6)
    assert stats.sent == 6 and stats.max_us < 10
    assert all(dt > 0 for dt in sim.sleeps)


def test_pace_without_spin_shows_the_oversleep() -> None:
    sim = SimClock(oversleep=300e-6)
    stats = pace(schedule(_frames([0.0, 0.01, 0.02])), lambda m: None,
                 clock=sim.clock, sleep=sim.sleep, spin_s=0.0)
    assert stats.median_us > 250  # what the spin phase is there to remove


def test_speed_ids_repeat_and_error_frames() -> None:
    frames = _frames([1.0, 1.1, 1.2, 1.3], ids=[1, 2, 1, 2])
    frames.append(can.Message(timestamp=1.35, is_error_frame=True))
    plan = list(schedule(frames, speed=2.0, ids=frozenset({1})))
    assert [(round(t, 9), m.arbitration_id) for t, m in plan] == [(0.0, 1), (0.1, 1)]
    plan = list(schedule(frames, repeat=2))
    assert len(plan) == 8 and all(not m.is_error_frame for _, m in plan)
    offs = [t for t, _ in plan]
    assert offs == sorted(offs) and offs[4] == pytest.approx(0.3 + 0.1)
    with pytest.raises(ValueError, match="speed"):
        list(schedule(frames, speed=0))
    assert parse_ids("0x100, 257") == frozenset({0x100, 257})
    with pytest.raises(ValueError, match="zz"):
        parse_ids("0x1,zz")


def test_max_speed_does_not_sleep() -> None:
    sim = SimClock()
    stats = pace(schedule(_frames([0.0, 10.0, 20.0])), lambda m: None, clock=sim.clock,
                 sleep=sim.sleep, max_speed=True)
    assert stats.sent == 3 and sim.sleeps == [] and stats.errors_s == []


def test_replay_onto_a_virtual_bus(tmp_path: Path) -> None:
    log = tmp_path / "r.mcap"
    write_frames(log, _frames([0.0, 0.002, 0.004, 0.006]))
    with can.Bus(interface="virtual", channel="rp") as tx, \
         can.Bus(interface="virtual", channel="rp") as rx:
        stats = replay(str(log), tx)
        got = [rx.recv(0.5) for _ in range(4)]
    assert stats.sent == 4
    assert [m.arbitration_id for m in got if m is not None] == [0x100, 0x101, 0x102, 0x103]


def test_replay_cli_errors_are_one_line(tmp_path: Path, capsys) -> None:
    assert main(["replay", str(tmp_path / "none.asc"), "-i", "virtual", "-c", "x"]) == 2
    assert main(["replay", str(tmp_path / "x.log"), "--ids", "0xZZ"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 2


@pytest.mark.bus
def test_replay_on_udp_bus_in_order_and_on_time(tmp_path: Path, capsys) -> None:
    n = 300
    log = tmp_path / "udp.blf"
    times = [10 + k * 0.001 for k in range(n)]
    write_frames(log, _frames(times, ids=[k % 0x700 for k in range(n)]))
    rx = can.Bus(interface="udp_multicast", channel="239.74.163.2", hop_limit=0)
    got: list[int] = []
    notifier = can.Notifier(rx, [lambda m: got.append(m.arbitration_id)])  # drain while sending
    try:
        t0 = time.perf_counter()
        assert main(["replay", str(log), "-i", "udp_multicast", "-c", "239.74.163.2"]) == 0
        took = time.perf_counter() - t0
        time.sleep(0.3)
    finally:
        notifier.stop()
        rx.shutdown()
    assert got == [k % 0x700 for k in range(n)]
    assert took >= 0.299
    out = capsys.readouterr().out
    assert f"sent {n} frames" in out and "median" in out
