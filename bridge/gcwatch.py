"""Garbage collection off a node's critical path: freeze the start-up heap, collect in the slack.

A full (generation 2) collection walks every tracked object of the process: after importing
numpy, scipy, cantools and python-control that is ~85,000, and it held the GIL for up to 53 ms
in a 1 kHz plant (measured with :class:`GcWatch`), so ticks were missed. Automatic collections
also start in whatever thread allocates, and the MCAP pump thread, preempted while collecting,
kept the loop from the GIL for up to 6 ms.

:class:`GcPacer` moves everything allocated before the loop into the permanent generation
(``gc.freeze``, so later collections walk only what the loop allocated), turns automatic
collection off, and collects the young generations when the loop asks (:meth:`GcPacer.poll`,
called where a tick's work is done) every ``every_s``, and all generations every ``full_every_s``.
The loops' per-tick objects (frames, signal dicts, log items) form no cycles, so reference
counting frees them at once; the soak benchmark checks that memory stays flat.
:class:`GcWatch` times every collection through ``gc.callbacks`` for the node's stats.
"""

from __future__ import annotations

import gc
import time
from typing import Any


class GcWatch:
    """Count and time the garbage collections of this process, by generation."""

    def __init__(self) -> None:
        self.count = [0, 0, 0]
        self.total_s = [0.0, 0.0, 0.0]
        self.max_s = [0.0, 0.0, 0.0]
        self._t0 = 0.0
        self._on = False

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        g = min(2, int(info.get("generation", 0)))
        dt = time.perf_counter() - self._t0
        self.count[g] += 1
        self.total_s[g] += dt
        self.max_s[g] = max(self.max_s[g], dt)

    def start(self) -> GcWatch:
        if not self._on:
            gc.callbacks.append(self._callback)
            self._on = True
        return self

    def stop(self) -> None:
        if self._on:
            gc.callbacks.remove(self._callback)
            self._on = False

    def summary(self) -> dict[str, Any]:
        """``{"gen0": {"n": .., "total_ms": .., "max_us": ..}, ...}`` (a collection is counted
        under the oldest generation it walked)."""
        return {f"gen{g}": {"n": self.count[g], "total_ms": round(self.total_s[g] * 1e3, 3),
                            "max_us": round(self.max_s[g] * 1e6, 1)} for g in range(3)}


class GcPacer:
    """Collections at the loop's chosen points only (see the module docstring).

    Parameters
    ----------
    every_s : float
        Collect generations 0 and 1 this often, s.
    full_every_s : float
        Collect every generation this often, s.
    clock : callable
        Monotonic clock, s.
    """

    def __init__(self, every_s: float = 0.05, full_every_s: float = 10.0,
                 clock: Any = time.monotonic) -> None:
        if not (0 < every_s <= full_every_s):
            raise ValueError(f"every_s={every_s!r}, full_every_s={full_every_s!r}: expected "
                             f"0 < every_s <= full_every_s")
        self.every_s, self.full_every_s = every_s, full_every_s
        self._now = clock
        self.watch = GcWatch()
        self.frozen = 0
        self._next = self._next_full = 0.0
        self._was_enabled = True
        self._on = False

    def start(self) -> GcPacer:
        """Freeze the heap so far, turn automatic collection off, start timing."""
        if self._on:
            return self
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        self.frozen = gc.get_freeze_count()
        gc.disable()
        self.watch.start()
        now = self._now()
        self._next, self._next_full = now + self.every_s, now + self.full_every_s
        self._on = True
        return self

    def poll(self) -> None:
        """Collect what is due; call it where the loop has slack."""
        if not self._on:
            return
        now = self._now()
        if now < self._next:
            return
        self._next = now + self.every_s
        if now >= self._next_full:
            self._next_full = now + self.full_every_s
            gc.collect(2)
        else:
            gc.collect(1)

    def stop(self) -> None:
        """Automatic collection back as it was; the frozen objects back in the heap."""
        if not self._on:
            return
        self._on = False
        self.watch.stop()
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()

    def summary(self) -> dict[str, Any]:
        return {"frozen_objects": self.frozen, "every_s": self.every_s,
                "full_every_s": self.full_every_s, **self.watch.summary()}

    def __enter__(self) -> GcPacer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
