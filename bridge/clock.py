"""The two tick clocks of a bench node: real time (absolute deadlines) and lockstep.

A node's loop is the same under both::

    clock.start()
    while running:
        clock.wait(poll, ready)   # receive frames until the next tick may start
        ...one tick of work...
        clock.done()              # end of the tick's work (deadline check)

``poll(timeout_s)`` receives and handles frames for at most ``timeout_s`` seconds (it may return
earlier, e.g. after one frame); ``ready()`` says whether the answer to the previous tick is in.

:class:`RealTimeClock` puts tick ``k`` at ``t0 + k / rate_hz`` on :func:`time.perf_counter`
(absolute deadlines, so errors never accumulate). It waits by calling ``poll`` until ``spin_s``
before the deadline, then spins (still polling with a zero timeout), because OS sleeps overshoot
by 50 us to 1 ms. A tick *misses its deadline* when its work ends after the next tick's start.
It records each tick's start lateness (the jitter; ``late_s`` is the current tick's). A tick
that starts late still polls the bus once, for ``LATE_POLL_S``, so a node reads what arrived
while it was stalled before it judges anyone's answer as missing (not a zero timeout: with
software filters, as on udp_multicast, python-can's ``recv(0)`` gives up at the first frame its
filter drops, such as the node's own looped-back frames queued before the answers). When the
loop falls more than ``max_lag`` ticks behind, the schedule is re-anchored at now (``slips``
counts it) instead of bursting.

:class:`LockstepClock` starts tick ``k+1`` as soon as ``ready()`` is true, or after
``timeout_s`` (counted in ``timeouts``): deterministic results over a real bus, as fast as the
two nodes allow.

Written by hand: the deadline/spin/jitter bookkeeping is a few lines and no library does it with a
receive callback (python-can's ``MessageSync`` only sleeps, see :mod:`bridge.replay`).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from typing import Protocol

from bridge.latency import Durations, percentiles_us

Poll = Callable[[float], None]

#: Spin before a deadline under SCHED_FIFO, s. A FIFO thread's timed wait overshoots far less
#: than a normal one's (select with a 0.5 ms timeout, measured here: p50 17 us, p99 46 us,
#: p99.9 262 us), and at 1 kHz the default 300 us spin alone was 30 % of a core, which the
#: nodes' MCAP writer processes need. A tick starting 0.3 ms late is not a miss.
FIFO_SPIN_S = 60e-6
Ready = Callable[[], bool]
#: A late tick's one poll, s: enough to read past a few filtered frames to the answers behind.
LATE_POLL_S = 200e-6


def _never_ready() -> bool:
    return False


class Clock(Protocol):
    """What a node loop needs from a clock."""

    kind: str
    rate_hz: float
    ticks: int
    misses: int

    def start(self) -> None: ...
    def wait(self, poll: Poll, ready: Ready | None = None) -> None: ...
    def done(self) -> None: ...
    def summary(self) -> dict[str, object]: ...


class RealTimeClock:
    """Fixed-rate ticks on absolute deadlines (see the module docstring).

    Parameters
    ----------
    rate_hz : float
        Tick rate, Hz (> 0, at most 20 kHz).
    spin_s : float
        Spin (busy-poll) for this long before each deadline, s.
    max_lag : int
        Ticks behind schedule before re-anchoring.
    clock : callable
        Monotonic clock in seconds (tests pass a simulated one).
    """

    kind = "realtime"

    def __init__(self, rate_hz: float, spin_s: float = 300e-6, max_lag: int = 50,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz)
                and 0 < rate_hz <= 20_000):
            raise ValueError(f"clock rate {rate_hz!r} Hz: expected a number in (0, 20000]")
        if not (0 <= spin_s < 1.0 / rate_hz + 1e-3):
            raise ValueError(f"spin_s={spin_s!r}: expected 0 <= spin_s < one tick")
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.spin_s = float(spin_s)
        self.max_lag = int(max_lag)
        self._now = clock
        self.t0 = 0.0
        self.ticks = 0  # ticks started
        self.misses = 0
        self.slips = 0
        self.lateness = Durations()  # start lateness of each tick, s
        self._k = -1
        self._due = 0.0
        self.late_s = 0.0  # start lateness of the current tick, s

    def start(self) -> None:
        """Anchor tick 0 at now."""
        self.t0 = self._now()
        self._k = -1

    def deadline(self, k: int) -> float:
        """Start time of tick ``k`` on the clock, s."""
        return self.t0 + k * self.dt

    def wait(self, poll: Poll, ready: Ready | None = None) -> None:
        """Poll until the next tick is due (``ready`` is ignored: time decides)."""
        k = self._k + 1
        due = self.deadline(k)
        now = self._now()
        if now - due > self.max_lag * self.dt:  # far behind: start again from now
            self.slips += 1
            self.t0 += (now - due)
            due = now
        spin = self.spin_s
        polled = False
        while True:
            left = due - now
            if left <= 0:
                break
            poll(left - spin if left > spin else 0.0)
            polled = True
            now = self._now()
        self.late_s = now - due
        if not polled:  # late: still read what came in meanwhile
            poll(LATE_POLL_S)
        self.lateness.append(self.late_s)
        self._k = k
        self._due = due
        self.ticks += 1

    def done(self) -> None:
        """End of the current tick's work: a miss if it ended after the next tick's start."""
        if self._now() > self._due + self.dt:
            self.misses += 1

    def summary(self) -> dict[str, object]:
        """Counts and the start-lateness (jitter) distribution in us."""
        return {"kind": self.kind, "rate_hz": self.rate_hz, "ticks": self.ticks,
                "misses": self.misses, "slips": self.slips,
                "jitter_us": percentiles_us(self.lateness, (50, 99, 99.9))}


class LockstepClock:
    """Advance as soon as the answer to the previous tick is in, or after ``timeout_s``.

    Parameters
    ----------
    rate_hz : float
        Nominal tick rate, Hz (the simulation's dt; wall time is not paced).
    timeout_s : float
        Longest wait for an answer, s.
    """

    kind = "lockstep"

    def __init__(self, rate_hz: float, timeout_s: float = 0.05,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"clock rate {rate_hz!r} Hz: expected a finite number > 0")
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"lockstep timeout {timeout_s!r} s: expected > 0")
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.timeout_s = float(timeout_s)
        self._now = clock
        self.ticks = 0
        self.misses = 0  # lockstep never misses a deadline
        self.timeouts = 0
        self.late_s = 0.0  # lockstep ticks are never late
        self.wait_s = Durations()

    def start(self) -> None:
        self.ticks = 0

    def wait(self, poll: Poll, ready: Ready | None = None) -> None:
        """Poll until ``ready()`` (not before the first tick) or the timeout."""
        is_ready = ready or _never_ready
        if self.ticks > 0:
            t_start = self._now()
            end = t_start + self.timeout_s
            while not is_ready():
                left = end - self._now()
                if left <= 0:
                    self.timeouts += 1
                    break
                poll(left)
            self.wait_s.append(self._now() - t_start)
        self.ticks += 1

    def done(self) -> None:
        """Nothing to check: lockstep ticks have no deadline."""

    def summary(self) -> dict[str, object]:
        return {"kind": self.kind, "rate_hz": self.rate_hz, "ticks": self.ticks,
                "misses": 0, "timeouts": self.timeouts,
                "wait_us": percentiles_us(self.wait_s, (50, 99))}


def make_clock(kind: str, rate_hz: float, *, lockstep_timeout_s: float = 0.05) -> Clock:
    """``"realtime"`` or ``"lockstep"`` clock at ``rate_hz``."""
    if kind == "realtime":
        return RealTimeClock(rate_hz)
    if kind == "lockstep":
        return LockstepClock(rate_hz, lockstep_timeout_s)
    raise ValueError(f"clock {kind!r}: expected 'realtime' or 'lockstep'")


def follow_main_priority(below: int = 9, pid: int = 0) -> bool:
    """Give the calling helper thread (or process ``pid``) SCHED_FIFO ``below`` levels under the
    main thread's, when the main thread runs under SCHED_FIFO; returns whether it did.

    A helper at normal priority that holds the GIL can be preempted by any other process on a
    loaded host, and the real-time main thread then waits for the GIL (priority inversion: ms
    of stall). A FIFO helper below the main thread is only preempted by it, and hands the GIL
    over within ``sys.getswitchinterval()``.
    """
    if not hasattr(os, "sched_getscheduler"):
        return False
    try:
        main = threading.main_thread().native_id or 0
        if os.sched_getscheduler(main) != os.SCHED_FIFO:
            return False
        prio = max(1, os.sched_getparam(main).sched_priority - below)
        if (os.sched_getscheduler(pid) != os.SCHED_FIFO
                or os.sched_getparam(pid).sched_priority != prio):
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(prio))
        return True
    except OSError:
        return False
