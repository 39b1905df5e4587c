"""GcPacer: automatic collection off inside the loop, cycles still freed where the loop polls."""

from __future__ import annotations

import gc
import weakref

import pytest

from bridge.gcwatch import GcPacer, GcWatch


class _Node:
    def __init__(self) -> None:
        self.me = self  # a reference cycle: only the collector frees it


def test_pacer_collects_only_when_polled_and_restores_the_collector() -> None:
    now = [0.0]
    assert gc.isenabled()
    with GcPacer(every_s=0.05, full_every_s=1.0, clock=lambda: now[0]) as pacer:
        assert not gc.isenabled() and pacer.frozen > 1000  # the imports' objects
        dead = _Node()
        ref = weakref.ref(dead)
        del dead
        pacer.poll()  # not due yet
        assert ref() is not None
        now[0] = 0.06
        pacer.poll()
        assert ref() is None
        now[0] = 1.5
        pacer.poll()  # a full collection
        s = pacer.summary()
        assert s["gen1"]["n"] == 1 and s["gen2"]["n"] == 1 and s["gen0"]["n"] == 0
        assert s["gen2"]["max_us"] > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_watch_times_collections_and_bad_pacing_is_refused() -> None:
    w = GcWatch().start()
    gc.collect(0)
    gc.collect(2)
    w.stop()
    gc.collect()  # not counted any more
    s = w.summary()
    assert s["gen0"]["n"] == 1 and s["gen2"]["n"] == 1
    with pytest.raises(ValueError, match="every_s"):
        GcPacer(every_s=2.0, full_every_s=1.0)
