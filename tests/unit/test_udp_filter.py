"""The udp_multicast kernel receive filter: its program, its check, and the kernel using it."""

from __future__ import annotations

import random
import time

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from bridge.bus import subscribe
from bridge.udp_filter import MAX_IDS, PAYLOAD, layout_holds, program, run_filter

UDP_HEADER = bytes(PAYLOAD)


def _packet(arbitration_id: int, extended: bool, **kw: object) -> bytes:
    msg = can.Message(timestamp=time.time(), arbitration_id=arbitration_id,
                      is_extended_id=extended, **kw)  # type: ignore[arg-type]
    return UDP_HEADER + pack_message(msg)


def test_passes_exactly_the_wanted_ids_in_every_width() -> None:
    # fixint, uint8, uint16 and uint32 IDs (msgpack's widths), standard and extended
    wanted = [0x05, 0x7F, 0x80, 0xFF, 0x100, 0x7FF, 0x1_0000, 0x1FFF_FFFF]
    prog = program(wanted)
    rng = random.Random(7)
    others = {rng.randrange(0, 0x2000_0000) for _ in range(300)} | {0x06, 0x81, 0x101, 0x7FE}
    for i in wanted:
        assert run_filter(prog, _packet(i, i > 0x7FF)), hex(i)
    for i in others - set(wanted):
        assert not run_filter(prog, _packet(i, i > 0x7FF)), hex(i)


def test_frames_of_every_kind_are_judged_by_id_alone() -> None:
    prog = program([0x18])
    for kw in ({"data": b""}, {"data": bytes(64), "is_fd": True, "bitrate_switch": True},
               {"is_remote_frame": True, "dlc": 8}, {"is_error_frame": True}):
        assert run_filter(prog, _packet(0x18, False, **kw)), kw
        assert not run_filter(prog, _packet(0x19, False, **kw)), kw


def test_what_is_not_a_python_can_frame_passes() -> None:
    prog = program([0x18])
    assert run_filter(prog, UDP_HEADER + b"short")
    assert run_filter(prog, UDP_HEADER + bytes(80))
    odd = bytearray(_packet(0x19, False))
    odd[PAYLOAD + 11] = 0x00  # an integer timestamp: another layout
    assert run_filter(prog, bytes(odd))


def test_the_layout_is_checked_against_the_installed_python_can() -> None:
    ids = [0x10, 0x18, 0x100, 0x1FFF_FFF0]
    assert layout_holds(program(ids), ids)
    wrong = [(c, jt, jf, k + 1 if c == 0x30 and k == PAYLOAD + 35 else k)
             for c, jt, jf, k in program(ids)]  # reads the ID one byte off
    assert not layout_holds(wrong, ids)
    top = [0x7FF, 0x7FE, 0x1FFF_FFFF, 0x1FFF_FFFE]  # an unwanted ID to test is found below
    assert layout_holds(program(top), top)


@pytest.mark.parametrize("ids", [[], list(range(MAX_IDS + 1))])
def test_id_counts_out_of_range_are_refused(ids: list[int]) -> None:
    with pytest.raises(ValueError, match=r"ids: expected 1 \.\. 200"):
        program(ids)


@pytest.mark.bus
def test_the_kernel_drops_what_the_filter_drops() -> None:
    tx = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=43191, hop_limit=0)
    rx = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=43191, hop_limit=0)
    try:
        subscribe(rx, [0x18, 0x100])
        rx.set_filters(None)  # python-can's software filter off: what arrives is the kernel's
        for i in (0x10, 0x18, 0x20, 0x100, 0x101, 0x18):
            tx.send(can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False))
        got: list[int] = []
        deadline = time.monotonic() + 5.0  # a hang guard, not a timing assertion
        while len(got) < 3 and time.monotonic() < deadline:
            msg = rx.recv(0.1)
            if msg is not None:
                got.append(msg.arbitration_id)
        assert rx.recv(0.2) is None
        assert got == [0x18, 0x100, 0x18]
    finally:
        tx.shutdown()
        rx.shutdown()
