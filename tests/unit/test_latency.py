"""Durations: exact percentiles up to the cap, within 0.5 % after it, memory bounded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.clock import percentiles_us
from bridge.latency import N_BINS, Durations


def _exact(xs: np.ndarray, q: float) -> float:
    s = np.sort(xs)
    return float(s[min(len(s) - 1, max(0, math.ceil(q / 100 * len(s)) - 1))]) * 1e6


def test_exact_below_the_cap_is_percentiles_us() -> None:
    rng = np.random.default_rng(4)
    xs = rng.lognormal(np.log(300e-6), 0.5, 5000)
    d = Durations(exact_cap=5000)
    for x in xs:
        d.append(float(x))
    assert d.exact and len(d) == 5000
    assert percentiles_us(d, (50, 99, 99.9)) == percentiles_us(list(xs), (50, 99, 99.9))


def test_histogram_after_the_cap_within_half_a_percent() -> None:
    rng = np.random.default_rng(7)
    xs = np.concatenate([rng.lognormal(np.log(300e-6), 0.6, 60_000),
                         rng.uniform(2e-3, 60e-3, 300), [0.0, -1e-6, 5e3]])
    d = Durations(exact_cap=1000)
    for x in xs:
        d.append(float(x))
    assert not d.exact and len(d.raw()) == 0 and len(d) == len(xs)
    got = d.percentiles_us((1, 50, 99, 99.9))
    for q in (50, 99, 99.9):
        assert got[f"p{q:g}"] == pytest.approx(_exact(xs, q), rel=0.005), q
    assert got["p1"] == pytest.approx(_exact(xs, 1), rel=0.005)
    assert got["max"] == 5e9 and got["n"] == len(xs)  # exact, beyond the last bin
    assert d._hist is not None and len(d._hist) == N_BINS  # memory: fixed
    assert sum(d._hist) == len(xs)  # every value counted once, before the cap and after


def test_bad_cap() -> None:
    with pytest.raises(ValueError, match="exact_cap"):
        Durations(exact_cap=0)
