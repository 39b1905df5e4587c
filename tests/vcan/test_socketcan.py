"""SocketCAN behaviour on vcan0 and a vxcan pair: CAN FD, point-to-point, timestamps, filters."""

from __future__ import annotations

import itertools
import random
import socket
import struct
import threading
import time

import can
import pytest
from conftest import OpenBus
from vcan_helpers import drain

from bridge.bus import subscribe

pytestmark = pytest.mark.vcan

FD_LENGTHS = (0, 8, 12, 16, 20, 24, 32, 48, 64)


def test_can_fd_64_byte_frames(open_bus: OpenBus) -> None:
    tx = open_bus("vcan0", fd=True)
    rx_fd = open_bus("vcan0", fd=True)
    rx_classic = open_bus("vcan0", fd=False)
    rng = random.Random(6)
    sent = []
    for n in FD_LENGTHS:
        msg = can.Message(arbitration_id=0x3A0 + n, is_extended_id=False, is_fd=True,
                          bitrate_switch=True, data=bytes(rng.randrange(256) for _ in range(n)))
        tx.send(msg)
        sent.append(msg)
    got = drain(rx_fd)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, bytes(m.data)) for m in sent
    ]
    assert all(m.is_fd and m.bitrate_switch for m in got)
    assert got[-1].dlc == 64
    # a socket without CAN_RAW_FD_FRAMES is not given FD frames at all
    assert drain(rx_classic) == []


def test_vxcan_pair_is_a_point_to_point_link(open_bus: OpenBus) -> None:
    end0 = open_bus("vxcan0")
    end1 = open_bus("vxcan1")
    on_vcan = open_bus("vcan0")
    end0.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=b"\x00\x01"))
    end1.send(can.Message(arbitration_id=0x11, is_extended_id=False, data=b"\x01\x00"))
    at1 = drain(end1)
    at0 = drain(end0)
    assert [(m.arbitration_id, m.channel) for m in at1] == [(0x10, "vxcan1")]
    assert [(m.arbitration_id, m.channel) for m in at0] == [(0x11, "vxcan0")]
    assert drain(on_vcan) == [], "vxcan frames leaked onto vcan0"


def test_kernel_receive_timestamps(open_bus: OpenBus) -> None:
    tx = open_bus("vcan0")
    rx = open_bus("vcan0")
    stamps: list[tuple[float, float, float]] = []  # (before send, kernel stamp, after recv)
    for i in range(50):
        before = time.time()
        tx.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=[i]))
        msg = rx.recv(timeout=1.0)
        assert msg is not None and msg.data[0] == i
        stamps.append((before, msg.timestamp, time.time()))
        time.sleep(0.002)
    kernel = [s[1] for s in stamps]
    assert all(b > a for a, b in itertools.pairwise(kernel)), "not increasing"
    for before, stamp, after in stamps:
        # the stamp is taken by the kernel between our send and our recv (same clock)
        assert before - 0.001 <= stamp <= after + 0.001
    assert abs(kernel[-1] - time.time()) < 5.0


def std_or_ext(rng: random.Random) -> tuple[int, bool]:
    if rng.random() < 0.5:
        return rng.randrange(0x800), False
    return rng.randrange(0x20000000), True


def test_a_frame_queued_before_the_kernel_filter_never_reaches_the_node(
        open_bus: OpenBus) -> None:
    rx = open_bus("vcan0")  # bound, no filter yet: what python-can's constructor does first
    tx = open_bus("vcan0")
    tx.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=bytes(8)))
    time.sleep(0.05)  # queued in rx's socket, unfiltered
    subscribe(rx, [0x123])
    tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)))
    got = [m.arbitration_id for m in iter(lambda: rx.recv(0.2), None)]
    assert got == [0x123]


def test_kernel_filters_pass_only_matching_ids(open_bus: OpenBus) -> None:
    filters: list[can.typechecking.CanFilter] = [
        {"can_id": 0x123, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x18DAF100, "can_mask": 0x1FFFFF00, "extended": True},
    ]
    rx = open_bus("vcan0", can_filters=filters)
    tx = open_bus("vcan0")
    # the filters are in the kernel socket, not only applied by python-can
    raw = rx.socket.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 64)  # type: ignore[attr-defined]
    assert len(raw) == 2 * struct.calcsize("=II")

    rng = random.Random(1234)
    flood = [std_or_ext(rng) for _ in range(1500)]
    flood += [(0x123, False), (0x123, True), (0x18DAF1AB, True), (0x18DAF1AB & 0x7FF, False)]
    rng.shuffle(flood)

    def wanted(can_id: int, ext: bool) -> bool:
        return (not ext and can_id == 0x123) or (ext and can_id & 0x1FFFFF00 == 0x18DAF100)

    got: list[can.Message] = []
    stop = threading.Event()

    def receive() -> None:
        while True:
            m = rx.recv(timeout=0.1)
            if m is not None:
                got.append(m)
            elif stop.is_set():
                return

    reader = threading.Thread(target=receive)
    reader.start()
    for k, (can_id, ext) in enumerate(flood):
        tx.send(can.Message(arbitration_id=can_id, is_extended_id=ext, data=k.to_bytes(2, "big")))
        if k % 50 == 49:
            time.sleep(0.001)  # leave the reader room: the test is about filters, not overload
    stop.set()
    reader.join()
    expected = [(i, e) for i, e in flood if wanted(i, e)]
    assert len(expected) >= 3
    assert [(m.arbitration_id, m.is_extended_id) for m in got] == expected
