"""Build the next road test's road off the plant's loop (real time) or at once (lockstep).

An ISO 8608 road of 30 s at 1 kHz takes ~50 ms to build (``sim.roads.make_road``: the
spectrum's inverse FFT and the rear wheels' delay). On the loop thread that is 50 ticks late at
1 kHz. (It was the suspect for the ~32 deadline misses at every road-test change of a 30-minute
soak; a 300 s soak with this builder still had ~33, so the misses have another cause, or the
build's numpy calls hold the GIL: docs/bench.md.) Under the real-time clock the plant
starts the road test at the first tick after its road is ready; under the lockstep clock, which
has no deadlines, the road is built in the tick the command arrived, as before, so lockstep runs
stay deterministic.

Written by hand: one helper thread per request and a generation counter (a newer request or a
cancel discards an older build); ``concurrent.futures`` would add an executor to shut down for
the same two lines.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from bridge.clock import follow_main_priority
from bridge.protocol import ROAD_NAMES, ControllerMode
from sim.roads import Road, make_road


class RoadBuilder:
    """Roads requested by the loop, built in a helper thread or in the caller.

    Parameters
    ----------
    background : bool
        Build in a helper thread (real-time clock) or at once in :meth:`request` (lockstep).
    """

    def __init__(self, background: bool) -> None:
        self.background = background
        self._gen = 0
        self._lock = threading.Lock()
        self._ready: tuple[int, Road | BaseException, Any, float] | None = None
        self.pending = False

    def request(self, build: Callable[[], Road], info: Any) -> None:
        """Build ``build()`` (a newer request replaces a pending one); ``info`` comes back with
        the road from :meth:`poll`."""
        with self._lock:
            self._gen += 1
            gen = self._gen
            self._ready = None
            self.pending = True
        if not self.background:
            self._build(gen, build, info)
            return

        def work() -> None:
            follow_main_priority()  # holds the loop's GIL: not to be preempted by others
            self._build(gen, build, info)

        threading.Thread(target=work, name="road-builder", daemon=True).start()

    def _build(self, gen: int, build: Callable[[], Road], info: Any) -> None:
        t0 = time.perf_counter()
        try:
            out: Road | BaseException = build()
        except Exception as exc:  # handed to the loop, which reports it
            out = exc
        with self._lock:
            if gen == self._gen:
                self._ready = (gen, out, info, time.perf_counter() - t0)

    def cancel(self) -> None:
        """Forget a pending request (a build in progress is discarded when it ends)."""
        with self._lock:
            self._gen += 1
            self._ready = None
            self.pending = False

    def poll(self) -> tuple[Road, Any, float] | None:
        """``(road, info, build time [s])`` once the latest request is built, else None.

        Raises
        ------
        Exception
            What the build raised.
        """
        if self._ready is None:
            return None
        with self._lock:
            ready, self._ready = self._ready, None
            if ready is None:
                return None
            self.pending = False
        _, out, info, took = ready
        if isinstance(out, BaseException):
            raise out
        return out, info, took


def road_request(road_id: int, speed: float, duration: float, seed: int, controller_mode: int,
                 wheelbase: float, rate_hz: float, test_id: int,
                 ) -> tuple[Callable[[], Road], dict[str, Any]] | None:
    """What a ``start_road_test`` command asks for: the road's builder and the test's info
    (``road``, ``speed_mps`` m/s, ``duration_s`` s, ``seed``, ``controller``, ``test_id``);
    None for a command out of range (unknown road, speed or duration <= 0)."""
    if not 0 <= road_id < len(ROAD_NAMES) or speed <= 0 or duration <= 0:
        return None
    name = ROAD_NAMES[road_id]
    info = {"road": name, "speed_mps": speed, "duration_s": duration, "seed": seed,
            "controller": ControllerMode(controller_mode).name, "test_id": test_id & 0xFF}
    return (lambda: make_road(name, speed, duration, wheelbase, rate_hz, seed)), info
