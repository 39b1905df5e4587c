"""Receive filters: each node subscribes only to the DBC messages it receives (python-can
``can_filters``; kernel filters on socketcan are checked in tests/vcan/test_bench_vcan.py)."""

from __future__ import annotations

import argparse
import os
import random

import can
import pytest

from bridge.bus import NodeBus, node_receive_ids, open_bus, receive_filters, subscribe
from bridge.codec import Codec
from tools.runfiles import open_node_bus

EXT = 0x8000_0000
PORT = 45300 + os.getpid() % 300


def _ids(codec: Codec, *names: str) -> set[int]:
    return {codec.frame_id(n) for n in names}


def test_node_receive_ids_follow_the_dbc_receivers() -> None:
    ctrl, plant, rig = Codec(node="CONTROLLER"), Codec(node="PLANT"), Codec(node="RIG")
    assert node_receive_ids(ctrl) == _ids(ctrl, "IMU_X", "IMU_Y", "IMU_Z", "BENCH_Command",
                                          "PLANT_Status", "AUTH_RIG", "AUTH_PLANT", "LOOKAHEAD")
    assert node_receive_ids(plant) == _ids(plant, "ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR",
                                           "POST_FL", "POST_FR", "POST_RL", "POST_RR",
                                           "BENCH_Command", "CTRL_Status", "AUTH_CTRL",
                                           "AUTH_RIG")
    assert _ids(rig, "PLANT_Result", "CTRL_Status", "IMU_X") <= node_receive_ids(rig)
    fd = Codec(node="CONTROLLER", fd=True)
    assert node_receive_ids(fd) == _ids(fd, "PLANT_FD", "BENCH_Command", "AUTH_RIG", "AUTH_PLANT",
                                        "LOOKAHEAD")
    assert node_receive_ids(Codec()) == frozenset()  # a passive codec (monitor) takes all


def test_receive_filters_name_the_frame_format() -> None:
    assert receive_filters([0x18, 0x18 | EXT, 0x18]) == [
        {"can_id": 0x18, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x18, "can_mask": 0x1FFF_FFFF, "extended": True},
    ]
    assert receive_filters([]) == []


def _flood(bus: can.BusABC, wanted: set[int], n: int = 300, seed: int = 7) -> list[int]:
    """Send ``n`` seeded frames, standard and extended, about a third of them wanted."""
    rng = random.Random(seed)
    pool = sorted(wanted)
    sent = []
    for _ in range(n):
        if rng.random() < 0.3:
            key = rng.choice(pool)
        elif rng.random() < 0.5:
            key = rng.choice(pool) ^ EXT  # same number, the other format
        else:
            key = rng.randrange(0x800) if rng.random() < 0.5 else rng.randrange(1 << 29) | EXT
        bus.send(can.Message(arbitration_id=key & 0x1FFF_FFFF, is_extended_id=bool(key & EXT),
                             data=bytes(8)))
        sent.append(key)
    return sent


def _keys(bus: can.BusABC | NodeBus, timeout: float) -> list[int]:
    got = []
    while (m := bus.recv(timeout)) is not None:
        got.append(m.arbitration_id | (EXT if m.is_extended_id else 0))
    return got


def test_subscribe_on_a_virtual_bus_passes_exactly_the_ids() -> None:
    ctrl = Codec(node="CONTROLLER")
    wanted = set(node_receive_ids(ctrl))
    tx = can.Bus(interface="virtual", channel="filters")
    rx = can.Bus(interface="virtual", channel="filters")
    try:
        assert subscribe(rx, wanted) is not None
        sent = _flood(tx, wanted)
        assert _keys(rx, 0.05) == [k for k in sent if k in wanted]
        assert subscribe(rx, ()) is None  # nothing given: nothing changed
    finally:
        tx.shutdown()
        rx.shutdown()


def test_what_came_before_subscribing_is_not_heard() -> None:
    tx = can.Bus(interface="virtual", channel="before")
    rx = can.Bus(interface="virtual", channel="before")
    try:
        tx.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=bytes(8)))
        subscribe(rx, [0x10])
        assert rx.recv(0.05) is None  # queued before the filters: discarded
        tx.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=bytes(8)))
        assert _keys(rx, 0.05) == [0x10]
    finally:
        tx.shutdown()
        rx.shutdown()


@pytest.mark.bus
def test_open_node_bus_subscribes_the_controller_on_udp() -> None:
    args = argparse.Namespace(interface="udp_multicast", channel=None, bitrate=None, fd=False,
                              port=PORT, faults=None)
    ctrl = Codec(node="CONTROLLER")
    node = open_node_bus(args, ctrl)
    rig = open_node_bus(args, Codec(node="RIG"), receive_ids=[ctrl.frame_id("CTRL_Status")])
    tx = open_bus("udp_multicast", port=PORT)
    try:
        wanted = set(node_receive_ids(ctrl))
        sent = _flood(tx, wanted)
        got = _keys(node, 0.3)
        assert got == [k for k in sent if k in wanted]
        for key in got:
            ctrl.decode(can.Message(arbitration_id=key & 0x1FFF_FFFF,
                                    is_extended_id=bool(key & EXT), data=bytes(8)))
        assert sum(ctrl.stats.unknown_ids.values()) == 0
        status = ctrl.frame_id("CTRL_Status")  # the console asked for CTRL_Status only
        assert _keys(rig, 0.05) == [k for k in sent if k == status]
    finally:
        for b in (node, rig, tx):
            b.shutdown()
