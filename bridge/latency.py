"""Durations of a long run with bounded memory: exact percentiles first, a log histogram after.

A node records one duration a tick (its start lateness, the round trip, the controller's
latency). Kept raw, that is 8 bytes a tick: 29 MB an hour per series at 1 kHz, which the soak
benchmark saw as steady memory growth. :class:`Durations` keeps the first ``exact_cap`` values
raw (percentiles exact, as :func:`percentiles_us` gives them), then folds them into
a histogram of log-spaced bins 1 % wide from 0.1 us to 1000 s (2,316 counters, 18 KB) and counts
every later value there: a percentile is then the centre of its bin (within 0.5 %), ``max`` and
``n`` stay exact.

Written by hand: an HDR-style histogram is a few lines; the packages that do it (hdrhistogram)
are integer-only and heavier than this.
"""

from __future__ import annotations

import math
from array import array

LOW_S = 1e-7
RATIO = 1.01
_INV_LOG = 1.0 / math.log(RATIO)
N_BINS = 2 + math.ceil(math.log(1e3 / LOW_S) * _INV_LOG)  # bin 0: <= LOW_S; last: beyond 1000 s


def percentiles_us(values_s: array | list[float] | Durations,
                   qs: tuple[float, ...] = (50, 99)) -> dict[str, float]:
    """``{"p50": .., "p99": .., "max": .., "n": ..}`` of durations in seconds, as microseconds
    (a :class:`Durations` answers itself)."""
    if isinstance(values_s, Durations):
        return values_s.percentiles_us(qs)
    n = len(values_s)
    if n == 0:
        return {**{f"p{q:g}": math.nan for q in qs}, "max": math.nan, "n": 0}
    xs = sorted(values_s)
    out: dict[str, float] = {}
    for q in qs:
        i = min(n - 1, max(0, math.ceil(q / 100.0 * n) - 1))
        out[f"p{q:g}"] = xs[i] * 1e6
    out["max"] = xs[-1] * 1e6
    out["n"] = n
    return out


def _bin(x: float) -> int:
    if x <= LOW_S:
        return 0
    return min(N_BINS - 1, 1 + int(math.log(x / LOW_S) * _INV_LOG))


class Durations:
    """An append-only series of durations [s] (see the module docstring).

    Parameters
    ----------
    exact_cap : int
        Values kept raw before the histogram takes over (200,000: 200 s at 1 kHz, 1.6 MB).
    """

    def __init__(self, exact_cap: int = 200_000) -> None:
        if exact_cap < 1:
            raise ValueError(f"exact_cap={exact_cap!r}: expected >= 1")
        self.exact_cap = exact_cap
        self._raw = array("d")
        # counted from the first value on (an append costs 1.6 us in all): folding 200,000 raw
        # values at the cap in one go stalled a 1 kHz loop ~0.3 s (both nodes, 200 s into
        # every soak)
        self._counts = array("q", bytes(8 * N_BINS))
        self._hist: array | None = None
        self.n = 0
        self.max = -math.inf
        self.min = math.inf

    def append(self, x: float) -> None:
        """Add one duration, s."""
        self.n += 1
        if x > self.max:
            self.max = x
        if x < self.min:
            self.min = x
        self._counts[_bin(x)] += 1
        if self._hist is None:
            if len(self._raw) < self.exact_cap:
                self._raw.append(x)
                return
            self._hist, self._raw = self._counts, array("d")  # from now on, the histogram

    def __len__(self) -> int:
        return self.n

    @property
    def exact(self) -> bool:
        """Whether percentiles are exact (no more than ``exact_cap`` values so far)."""
        return self._hist is None

    def raw(self) -> array:
        """The raw values while :attr:`exact` (empty after the fold)."""
        return self._raw

    def percentiles_us(self, qs: tuple[float, ...] = (50, 99)) -> dict[str, float]:
        """``{"p50": .., "p99": .., "max": .., "n": ..}`` in us (the same keys and percentile
        definition as :func:`percentiles_us`)."""
        hist = self._hist
        if hist is None:
            return percentiles_us(self._raw, qs)
        n = self.n
        out: dict[str, float] = {}
        for q in qs:
            rank = min(n - 1, max(0, math.ceil(q / 100.0 * n) - 1)) + 1  # 1-based
            seen, i = 0, 0
            for i in range(N_BINS):
                seen += hist[i]
                if seen >= rank:
                    break
            if i == 0:
                value = self.min
            elif i == N_BINS - 1:
                value = self.max
            else:  # the bin's geometric centre, clamped to what was seen
                value = min(self.max, max(self.min, LOW_S * RATIO ** (i - 0.5)))
            out[f"p{q:g}"] = value * 1e6
        out["max"] = self.max * 1e6
        out["n"] = n
        return out
