"""The udp fast receive path gives a node the frames python-can's ``recv`` would, minus its own
IDs (counted), with the kernel's receive time, and waits no longer than asked."""

from __future__ import annotations

import time

import can
import pytest

from bridge.bus import NodeBus, open_bus, receive_filters
from bridge.udprecv import UdpReceiver, usable

pytestmark = pytest.mark.bus
PORT = 45871


def test_same_frames_as_python_can_without_the_dropped_ones() -> None:
    tx = open_bus("udp_multicast", port=PORT)
    ref = open_bus("udp_multicast", port=PORT)
    fast_bus = open_bus("udp_multicast", port=PORT)
    try:
        assert usable(fast_bus)
        for b in (ref, fast_bus):
            b.set_filters(receive_filters([0x18, 0x19, 0x10 | 0x8000_0000]))  # type: ignore[arg-type]
        reader = UdpReceiver(fast_bus, drop_ids=[0x19])
        sent = []
        for i in range(60):
            ident, ext = [(0x18, False), (0x19, False), (0x10, True), (0x10, False),
                          (0x7FF, False)][i % 5]
            msg = can.Message(arbitration_id=ident, is_extended_id=ext,
                              data=bytes([i, 1, 2, 3, 4, 5, 6, 7]))
            tx.send(msg)
            sent.append(msg)
        time.sleep(0.2)
        want = []
        while (m := ref.recv(0.2)) is not None:
            want.append(m)
        got = []
        while (m := reader.recv(0.2)) is not None:
            got.append(m)
        assert [(m.arbitration_id, m.is_extended_id) for m in want] == [
            (0x18, False), (0x19, False), (0x10, True)] * 12
        expect = [m for m in want if m.arbitration_id != 0x19]
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) for m in got] == [
            (m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) for m in expect]
        assert reader.dropped == 12
        assert all(abs(a.timestamp - b.timestamp) < 0.1 for a, b in zip(got, expect,
                                                                         strict=True))
        assert all(abs(m.timestamp - time.time()) < 5.0 for m in got)  # kernel wall time
        t0 = time.monotonic()
        assert reader.recv(0.05) is None
        assert 0.04 <= time.monotonic() - t0 < 1.0
        assert reader.recv(0.0) is None
    finally:
        for b in (tx, ref, fast_bus):
            b.shutdown()


def test_node_bus_counts_own_frames_dropped_on_the_fast_path() -> None:
    a = open_bus("udp_multicast", port=PORT + 1)
    try:
        node = NodeBus(a, own_ids=[0x10])
        assert node._fast is not None
        node.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=bytes(8)))
        node.send(can.Message(arbitration_id=0x11, is_extended_id=False, data=bytes(8)))
        assert node.recv(0.3) is None  # both are its own (the second by the echo rule)
        assert node.dropped_own == 2
    finally:
        a.shutdown()
