"""The plant's force and post path (sim/actuation.py): exact, tick by tick."""

from __future__ import annotations

import numpy as np
import pytest

from sim.actuation import Actuation, Posts
from sim.node_config import PlantNodeConfig

IN, OUT = [False] * 4, [True] * 4


def test_the_rate_limit_limits_at_the_tick_rate() -> None:
    act = Actuation(500.0, 5000.0, 2.5e5, 0.04)  # 500 N a 2 ms tick
    seen = [act.step([5000.0, -5000.0, 100.0, 0.0], IN) for _ in range(12)]
    assert seen[0] == ([500.0, -500.0, 100.0, 0.0], True)
    assert [f[0] for f, _ in seen] == [500.0 * n for n in range(1, 11)] + [5000.0, 5000.0]
    assert seen[-1] == ([5000.0, -5000.0, 100.0, 0.0], False)


def test_the_default_rate_limit_is_physical_and_binds_at_500_hz() -> None:
    cfg = PlantNodeConfig()
    per_tick = cfg.force_rate_limit / cfg.rate_hz
    assert per_tick == 500.0 < cfg.force_limit  # 5 kN take 10 ticks (20 ms), not one
    assert 0.01 <= cfg.force_ramp_s <= 0.1


def test_a_fallback_ramps_to_zero_within_the_ramp_time() -> None:
    act = Actuation(500.0, 5000.0, 2.5e5, 0.04)  # 20 ticks
    for _ in range(10):
        act.step([-4500.0, 2000.0, 0.0, 5000.0], IN)
    assert act.applied == [-4500.0, 2000.0, 0.0, 5000.0]
    ramp = [act.step([-4500.0, 2000.0, 0.0, 5000.0], OUT)[0] for _ in range(22)]
    fl = [f[0] for f in ramp]
    assert fl[:3] == [-4275.0, -4050.0, -3825.0]  # linear from the onset's force
    assert fl[19] == 0.0 and all(abs(a) > 0 for a in fl[:19])  # zero at the 20th tick
    assert all(f == [0.0] * 4 for f in ramp[19:])  # and stays there
    steps = [abs(b - a) for a, b in zip([-4500.0, *fl], fl, strict=False)]
    assert max(steps) <= 4500.0 / 20 + 1e-9  # no step: the old one-tick drop was 4.5 kN


def test_the_fallback_ramp_wins_over_a_slower_rate_limit() -> None:
    act = Actuation(500.0, 5000.0, 1e4, 0.01)  # 20 N a tick, yet zero within 5 ticks
    act.applied = [3000.0, 0.0, 0.0, 0.0]
    fl = [act.step([3000.0] * 4, OUT)[0][0] for _ in range(5)]
    assert fl == pytest.approx([2400.0, 1800.0, 1200.0, 600.0, 0.0])


def test_re_engagement_opens_under_a_ramp() -> None:
    act = Actuation(500.0, 5000.0, 1e9, 0.04)  # the rate limit out of the way: the envelope
    act.step([0.0] * 4, OUT)
    got = [act.step([5000.0, -5000.0, 100.0, 0.0], IN)[0] for _ in range(21)]
    assert [f[0] for f in got[:3]] == [250.0, 500.0, 750.0]
    assert [f[1] for f in got[:3]] == [-250.0, -500.0, -750.0]
    assert got[0][2] == 100.0  # a small command is not held back
    assert got[19] == [5000.0, -5000.0, 100.0, 0.0]  # open after the ramp time


def test_a_new_sequence_starts_at_zero_with_the_envelope_open() -> None:
    act = Actuation(500.0, 5000.0, 2.5e5, 0.04)
    act.step([0.0] * 4, OUT)
    act.reset()
    assert act.applied == [0.0] * 4
    assert act.step([400.0] * 4, IN) == ([400.0] * 4, False)  # only the rate limit applies


def test_bad_settings_are_refused_with_the_name() -> None:
    with pytest.raises(ValueError, match="force_rate_limit"):
        Actuation(500.0, 5000.0, 0.0, 0.04)
    with pytest.raises(ValueError, match="ramp_s"):
        Actuation(500.0, 5000.0, 2.5e5, -1.0)


def test_posts_hold_still_without_an_answer_and_stop_at_their_travel() -> None:
    posts = Posts(500.0, 6.5, 0.15)
    v, limited = posts.step(np.array([1.0, 10.0, -1.0, 1.0]),
                            [True, True, True, False])
    assert v.tolist() == pytest.approx([1.0, 6.5, -1.0, 0.0]) and limited
    for _ in range(200):
        v, _ = posts.step(np.array([1.0] * 4), [True] * 4)
    assert posts.z.tolist() == pytest.approx([0.15] * 4) and v.tolist() == pytest.approx([0.0] * 4)
