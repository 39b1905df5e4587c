"""Give the C heap's free pages back to the kernel now and then: glibc's ``malloc_trim(0)``.

A long-running MCAP writer process frees megabyte buffers (chunks, their compressed copies)
among small long-lived objects; glibc keeps what was freed inside its heaps (the main one and
each thread's arena) and releases only what lies at a heap's top, so resident memory creeps up
with the pattern of allocations rather than with what is in use. ``malloc_trim(0)`` walks every
arena and hands whole free pages back (``MADV_DONTNEED``), so the RSS follows what is in use.
Python's own small-object arenas are mmapped by Python, not glibc: this does not touch them.

Written by hand: one ``ctypes`` call; neither the standard library nor psutil offers it. A no-op
off glibc (musl, macOS).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Callable
from typing import Any


def _malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")
    try:
        fn: Any = ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None
    if fn is not None:
        fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
    return fn


class HeapTrimmer:
    """Call :meth:`poll` often; it trims at most every ``every_s`` seconds.

    Parameters
    ----------
    every_s : float
        Shortest time between two trims, s.
    clock : callable
        Monotonic clock, s.
    """

    def __init__(self, every_s: float = 10.0, clock: Callable[[], float] = time.monotonic
                 ) -> None:
        if not every_s > 0:
            raise ValueError(f"every_s={every_s!r}: expected > 0 s")
        self.every_s = every_s
        self._now = clock
        self._trim = _malloc_trim()
        self._next = clock() + every_s
        self.trims = 0
        self.total_s = 0.0  # time spent in malloc_trim

    @property
    def available(self) -> bool:
        """Whether this C library has ``malloc_trim`` (glibc)."""
        return self._trim is not None

    def poll(self) -> bool:
        """Trim if due; True if it did."""
        now = self._now()
        if self._trim is None or now < self._next:
            return False
        self._next = now + self.every_s
        t0 = time.perf_counter()
        self._trim(0)
        self.total_s += time.perf_counter() - t0
        self.trims += 1
        return True
