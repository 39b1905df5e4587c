"""bridge.guardbus: a bus whose frames are all refused still returns within its timeout."""

from __future__ import annotations

import can

from bridge.authkey import AuthKey
from bridge.codec import Codec
from bridge.guardbus import MAX_REFUSED_PER_CALL, GuardBus

KEY = AuthKey(bytes(range(32)), b"session1")
QUEUED = 200_000  # far more than recv can refuse in 0.1 s (several us each)


def test_a_backlog_of_refused_frames_does_not_hold_recv_past_its_timeout() -> None:
    tx = can.Bus(interface="virtual", channel="guard-backlog")
    rx = GuardBus(can.Bus(interface="virtual", channel="guard-backlog"), "PLANT", KEY)
    frame = Codec(node="CONTROLLER").encode("ACT_FL", {"ReplySeq": 1, "Force": 1.0, "Mode": 1})
    try:
        for _ in range(QUEUED):  # unsigned, right CRC: each refused (no sync yet: unsynced)
            tx.send(frame)
        assert rx.verifier is not None
        counts = rx.verifier.counts
        assert rx.recv(0.1) is None
        after_timeout = counts["unsynced"]
        assert 0 < after_timeout < QUEUED  # it returned with frames still queued
        assert rx.recv(0.0) is None  # recv(0): a bounded number of them, then None
        assert counts["unsynced"] - after_timeout == MAX_REFUSED_PER_CALL
    finally:
        tx.shutdown()
        rx.shutdown()
