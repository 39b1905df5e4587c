"""bridge.talkers: two senders on one ID are found; one lossy, jittery sender is not."""

from __future__ import annotations

import itertools
import random

import pytest

from bridge.talkers import TalkerWatch


def one_sender(n: int, rng: random.Random, drop: float = 0.0, dup: float = 0.0,
               jitter_periods: float = 0.0) -> list[int]:
    ev = []
    for i in range(n):
        if rng.random() < drop:
            continue
        t = i + rng.uniform(0, jitter_periods)
        ev.append((t, i & 15))
        if rng.random() < dup:
            ev.append((t + 1e-3, i & 15))
    return [c for _, c in sorted(ev)]


def two_senders(n: int, offset: int, rate: float) -> list[int]:
    ev = [(float(i), i & 15) for i in range(n)]
    j, t = 0, 0.37
    while t < n:
        ev.append((t, (j + offset) & 15))
        j, t = j + 1, t + 1 / rate
    return [c for _, c in sorted(ev)]


def episodes(seq: list[int]) -> int:
    w = TalkerWatch([0x10])
    reports = sum(w.feed(0x10, c) for c in seq)
    assert reports >= w.found.get(0x10, 0)
    return w.found.get(0x10, 0) if reports else 0


@pytest.mark.parametrize("kw", [{}, {"drop": 0.2}, {"drop": 0.5}, {"dup": 0.05},
                                {"jitter_periods": 2.0}, {"jitter_periods": 2.0, "drop": 0.2}])
def test_one_sender_is_never_two(kw: dict[str, float]) -> None:
    assert episodes(one_sender(20_000, random.Random(0), **kw)) == 0


@pytest.mark.parametrize("offset", [0, 3, 8])
@pytest.mark.parametrize("rate", [1.0, 0.5])
def test_two_senders_are_found(offset: int, rate: float) -> None:
    assert episodes(two_senders(500, offset, rate)) == 1


def test_a_rogue_that_follows_each_frame_with_counter_plus_one_is_found() -> None:
    seq = [c for i in range(200) for c in (i & 15, (i + 1) & 15)]
    assert episodes(seq) == 1


def test_other_ids_are_not_watched() -> None:
    w = TalkerWatch([0x10])
    assert not any(w.feed(0x11, c) for c in two_senders(200, 3, 1.0))


def test_a_lasting_second_talker_is_reported_again_so_every_test_is_told() -> None:
    w = TalkerWatch([0x10])
    reports = [i for i, c in enumerate(two_senders(2000, 3, 1.0)) if w.feed(0x10, c)]
    assert w.found == {0x10: 1} and len(reports) >= 10  # one episode, told every 250 frames
    assert all(b - a <= 260 for a, b in itertools.pairwise(reports))
