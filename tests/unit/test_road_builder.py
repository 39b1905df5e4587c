"""RoadBuilder: roads built off the plant's loop in real time, at once in lockstep."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from sim.road_builder import RoadBuilder
from sim.roads import Road, make_road


def _wait(builder: RoadBuilder, timeout_s: float = 30.0) -> tuple[Road, object, float]:
    deadline = time.monotonic() + timeout_s
    while (out := builder.poll()) is None:
        assert time.monotonic() < deadline, "road never built"
        time.sleep(0.001)
    return out


def test_lockstep_builds_in_the_request() -> None:
    b = RoadBuilder(background=False)
    b.request(lambda: make_road("iso-C", 10.0, 1.0, 2.68, 500.0, 3), {"test_id": 1})
    road, info, took = b.poll()  # type: ignore[misc]
    assert info == {"test_id": 1} and took >= 0 and not b.pending
    np.testing.assert_array_equal(road.v, make_road("iso-C", 10.0, 1.0, 2.68, 500.0, 3).v)
    assert b.poll() is None  # handed out once


def test_background_build_does_not_block_the_caller() -> None:
    release = threading.Event()

    def slow() -> Road:
        release.wait(10)
        return make_road("bumpy", 20.0, 1.0, 2.68, 500.0, 0)

    b = RoadBuilder(background=True)
    t0 = time.monotonic()
    b.request(slow, "a")
    assert time.monotonic() - t0 < 1.0  # returned while the build waits
    assert b.pending and b.poll() is None
    release.set()
    road, info, _ = _wait(b)
    assert info == "a" and road.v.shape == (500, 4) and not b.pending


def test_a_newer_request_or_a_cancel_discards_an_older_build() -> None:
    release = threading.Event()

    def held(seed: int) -> Road:
        release.wait(10)
        return make_road("iso-B", 10.0, 0.5, 2.68, 500.0, seed)

    b = RoadBuilder(background=True)
    b.request(lambda: held(1), "old")
    b.request(lambda: make_road("iso-B", 10.0, 0.5, 2.68, 500.0, 2), "new")
    assert _wait(b)[1] == "new"
    release.set()
    time.sleep(0.2)  # the old build ends now, after the newer one was handed out
    assert b.poll() is None
    b.request(lambda: held(3), "cancelled")
    b.cancel()
    time.sleep(0.2)
    assert b.poll() is None and not b.pending


def test_a_failed_build_is_raised_to_the_loop() -> None:
    b = RoadBuilder(background=True)
    b.request(lambda: make_road("iso-Z", 10.0, 1.0, 2.68, 500.0, 0), None)
    deadline = time.monotonic() + 30
    with pytest.raises(ValueError, match="class 'Z'"):
        while b.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.001)
