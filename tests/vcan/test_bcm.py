"""The kernel broadcast manager (CAN_BCM) behind python-can's ``send_periodic`` on vcan0."""

from __future__ import annotations

import itertools
import statistics
import time

import can
import pytest
from can.interfaces.socketcan import CyclicSendTask
from conftest import OpenBus
from vcan_helpers import drain

pytestmark = pytest.mark.vcan

PERIOD = 0.010  # s


def test_send_periodic_uses_bcm_with_accurate_period(open_bus: OpenBus) -> None:
    tx = open_bus("vcan0")
    rx = open_bus("vcan0", can_filters=[{"can_id": 0x321, "can_mask": 0x7FF, "extended": False}])
    msg = can.Message(arbitration_id=0x321, is_extended_id=False, data=[1, 2, 3, 4])
    task = tx.send_periodic(msg, PERIOD)
    try:
        assert isinstance(task, CyclicSendTask), "not the kernel broadcast manager"
        t_end = time.monotonic() + 1.0
        got: list[can.Message] = []
        while time.monotonic() < t_end:
            m = rx.recv(timeout=0.1)
            if m is not None:
                got.append(m)
        assert isinstance(task, can.ModifiableCyclicTaskABC)
        task.modify_data(can.Message(arbitration_id=0x321, is_extended_id=False, data=[9, 9]))
        after = [rx.recv(timeout=0.5) for _ in range(20)]  # frames queued before it, then new
    finally:
        task.stop()
    gaps = [b.timestamp - a.timestamp for a, b in itertools.pairwise(got)]
    assert 60 <= len(got) <= 120, f"{len(got)} frames in 1 s at a 10 ms period"
    # kernel timer in UML: median must be close, single gaps may jitter
    assert statistics.median(gaps) == pytest.approx(PERIOD, rel=0.15)
    assert all(bytes(m.data) == b"\x01\x02\x03\x04" for m in got)
    assert any(m is not None and bytes(m.data) == b"\x09\x09" for m in after)
    time.sleep(0.05)
    drain(rx)
    assert rx.recv(timeout=3 * PERIOD) is None, "frames kept coming after stop()"
