"""Replay a CAN log onto a bus with its original timing.

The pacing loop (:func:`pace`) takes a clock, a sleep and a send callable, so tests drive it on a
simulated clock and the bench on :func:`time.perf_counter`. It sleeps until ~``spin_s`` before a
frame is due, then spins on the clock, which puts frames within a few tens of microseconds of the
schedule on an idle host (OS sleeps alone overshoot by 50 us to 1 ms). Hand-written because
python-can's :class:`can.MessageSync` sleeps only (no spin) and reports no timing error.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import can

from bridge.logs import LogReadReport, iter_frames


@dataclass
class ReplayStats:
    """Timing of one replay: ``errors_s`` are send time minus schedule [s], one per frame sent."""

    sent: int = 0
    skipped: int = 0
    failed: int = 0
    duration_s: float = 0.0
    errors_s: list[float] = field(default_factory=list)
    interrupted: bool = False  # stopped by Ctrl-C (KeyboardInterrupt) before the end

    def _q(self, q: float) -> float:
        if not self.errors_s:
            return math.nan
        xs = sorted(self.errors_s)
        return xs[min(len(xs) - 1, max(0, math.ceil(q * len(xs)) - 1))]

    @property
    def median_us(self) -> float:
        return self._q(0.5) * 1e6

    @property
    def p99_us(self) -> float:
        return self._q(0.99) * 1e6

    @property
    def max_us(self) -> float:
        return max(self.errors_s) * 1e6 if self.errors_s else math.nan

    def summary(self) -> dict[str, float]:
        """JSON-able numbers: counts, duration [s] and timing error [us]."""
        return {
            "sent": self.sent,
            "skipped": self.skipped,
            "failed": self.failed,
            "duration_s": self.duration_s,
            "median_us": self.median_us,
            "p99_us": self.p99_us,
            "max_us": self.max_us,
            "interrupted": self.interrupted,
        }


@dataclass
class ReplayProgress:
    """Where a replay is, for a display in another thread (plain attributes, written as it goes).

    ``total`` frames to send (None with ``repeat=0``), ``span_s`` the schedule's length [s],
    ``sent`` frames sent so far, ``offset_s`` the schedule offset of the last one [s].
    """

    total: int | None = None
    span_s: float = 0.0
    sent: int = 0
    offset_s: float = 0.0


def parse_ids(text: str | None) -> frozenset[int] | None:
    """``"0x100,0x101,256"`` -> ids; ``None``/empty -> no filter. ValueError names the bad item."""
    if not text:
        return None
    ids = set()
    for item in text.split(","):
        item = item.strip()
        try:
            value = int(item, 0)
        except ValueError:
            raise ValueError(f"--ids item {item!r}: expected an integer like 0x100") from None
        if not 0 <= value <= 0x1FFFFFFF:
            raise ValueError(f"--ids item {item!r}: expected a CAN id 0 .. 0x1FFFFFFF")
        ids.add(value)
    return frozenset(ids)


def schedule(
    frames: Sequence[can.Message],
    *,
    speed: float = 1.0,
    ids: frozenset[int] | None = None,
    repeat: int = 1,
) -> Iterator[tuple[float, can.Message]]:
    """``(offset [s] from start, frame)`` pairs; error frames are left out (no bus sends them).

    ``repeat=0`` repeats forever; each pass starts one mean frame gap after the last frame.
    """
    if not speed > 0:
        raise ValueError(f"speed {speed!r}: expected > 0")
    chosen = [
        m for m in frames if not m.is_error_frame and (ids is None or m.arbitration_id in ids)
    ]
    if not chosen:
        return
    t0 = chosen[0].timestamp
    span = max(0.0, chosen[-1].timestamp - t0)
    period = span + (span / (len(chosen) - 1) if len(chosen) > 1 else 1e-3)
    n = 0
    while repeat == 0 or n < repeat:
        base = n * period
        for m in chosen:
            yield (base + max(0.0, m.timestamp - t0)) / speed, m
        n += 1


def pace(
    plan: Iterable[tuple[float, can.Message]],
    send: Callable[[can.Message], None],
    *,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
    spin_s: float = 200e-6,
    max_speed: bool = False,
    progress: ReplayProgress | None = None,
) -> ReplayStats:
    """Send each frame of ``plan`` when its offset [s] is due on ``clock``.

    Sleeps until ``spin_s`` before the due time, then spins. With ``max_speed`` frames go out
    back to back (errors are then not recorded). ``can.CanError`` from ``send`` counts as failed.
    Ctrl-C (``KeyboardInterrupt``) ends the replay: the stats so far come back with
    ``interrupted`` set. ``progress`` is updated after each frame.
    """
    stats = ReplayStats()
    start = clock()
    try:
        for offset, msg in plan:
            due = start + offset
            if not max_speed:
                while True:
                    left = due - clock()
                    if left <= 0:
                        break
                    if left > spin_s:
                        sleep(left - spin_s)
                stats.errors_s.append(clock() - due)
            try:
                send(msg)
                stats.sent += 1
            except can.CanError:
                stats.failed += 1
            if progress is not None:
                progress.sent, progress.offset_s = stats.sent, offset
    except KeyboardInterrupt:
        stats.interrupted = True
    stats.duration_s = clock() - start
    return stats


@contextmanager
def realtime(enabled: bool = True, priority: int = 10) -> Iterator[bool]:
    """Run the block under ``SCHED_FIFO`` (Linux, root or CAP_SYS_NICE); yields whether it took.

    On a loaded host this is what brings p99 from milliseconds to tens of microseconds: the
    spin phase can no longer be preempted by ordinary processes. The kernel's RT throttling
    (95 % by default) keeps a runaway loop from locking the machine. The old policy is restored.
    """
    if not enabled or not hasattr(os, "sched_setscheduler"):
        yield False
        return
    old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        yield False
        return
    try:
        yield True
    finally:
        os.sched_setscheduler(0, old_policy, old_param)


def _fresh(msg: can.Message) -> can.Message:
    out = copy.copy(msg)
    out.channel = None
    out.is_rx = False
    return out


def replay(
    path: str,
    bus: can.BusABC,
    *,
    speed: float = 1.0,
    repeat: int = 1,
    ids: frozenset[int] | None = None,
    max_speed: bool = False,
    rt: bool = False,
    report: LogReadReport | None = None,
    progress: ReplayProgress | None = None,
) -> ReplayStats:
    """Replay the log at ``path`` onto ``bus`` (see :func:`schedule` and :func:`pace`);
    ``rt`` asks for SCHED_FIFO during the replay (see :func:`realtime`). With ``report`` a
    damaged log is replayed up to the damage and ``report`` says where it stopped (else
    ``ValueError`` before anything is sent). ``progress`` gets the totals before the first
    frame is sent, then follows the replay (:func:`pace`)."""
    frames = list(iter_frames(path, tolerant=report is not None, report=report))
    skipped = sum(1 for m in frames if m.is_error_frame)
    if progress is not None:
        chosen = [m.timestamp for m in frames
                  if not m.is_error_frame and (ids is None or m.arbitration_id in ids)]
        progress.total = len(chosen) * repeat if repeat else None
        progress.span_s = (chosen[-1] - chosen[0]) / speed if len(chosen) > 1 else 0.0
    plan = ((t, _fresh(m)) for t, m in schedule(frames, speed=speed, ids=ids, repeat=repeat))
    with realtime(rt):
        stats = pace(plan, bus.send, max_speed=max_speed, progress=progress)
    stats.skipped = skipped * max(repeat, 1)
    return stats
