"""A kernel receive filter for python-can's udp_multicast bus: unwanted frames never wake a node.

python-can's udp_multicast filters in software: every datagram of the group is read, unpacked
and turned into a :class:`can.Message` (~8.5 us a frame here) before its ``can_filters`` drop
it, and every one wakes the reader. :func:`attach` gives the bus's socket a classic BPF filter
(``SO_ATTACH_FILTER``) that drops a datagram in the kernel when it is a python-can frame whose
arbitration ID is not wanted, before it is queued. It reads the ID where python-can's msgpack
encoding puts it, and checks that placement against the installed python-can's own
``pack_message`` (with :func:`run_filter`) before attaching. Any datagram not in that layout
passes, and python-can's software filters still run after it, so the kernel filter can only
drop frames they would drop too. Linux only; elsewhere nothing is attached.

Written by hand: no library builds socket filters for python-can's udp wire format (eBPF
toolkits need a compiler and more privileges than a socket option).
"""

from __future__ import annotations

import ctypes
import socket
import struct
import sys
import time
from collections.abc import Iterable
from typing import Any

import can

#: Where the UDP payload starts for a socket filter (the filter sees the UDP header first).
PAYLOAD = 8
#: python-can's msgpack map: {"timestamp": float64, "arbitration_id": int, ...}
_HEAD = (0, 0x8B), (1, 0xA9), (11, 0xCB), (20, 0xAE)  # map(11), str(9), float64, str(14)
_ID_AT = 35  # the ID's msgpack type byte
MAX_IDS = 200  # one comparison each; a jump reaches at most 255 instructions ahead

_SO_ATTACH_FILTER = 26
_LD_B, _LD_H, _LD_W, _LD_LEN = 0x30, 0x28, 0x20, 0x80
_JEQ, _JGE, _JA, _RET = 0x15, 0x35, 0x05, 0x06
_ACCEPT, _DROP = 0xFFFF_FFFF, 0

Insn = tuple[int, int, int, int]  # code, jt, jf, k (struct sock_filter)


def program(ids: Iterable[int]) -> list[Insn]:
    """The classic BPF program passing the python-can frames with these IDs (any frame
    format: python-can's filters tell standard from extended after it) and anything else that
    is not a python-can frame.

    Raises
    ------
    ValueError
        No IDs, or more than :data:`MAX_IDS` (a jump reaches 255 instructions at most). Each
        ID counts modulo 2**29: a frame-format flag above bit 28 is ignored.
    """
    wanted = sorted({int(i) & 0x1FFF_FFFF for i in ids})
    if not wanted or len(wanted) > MAX_IDS:
        raise ValueError(f"ids: expected 1 .. {MAX_IDS} arbitration IDs, got {len(wanted)}")
    p, i = PAYLOAD, _ID_AT
    # (code, jump if true, jump if false, k): a jump is a label or None (the next instruction)
    asm: list[tuple[int, str | None, str | None, int | str]] = [
        (_LD_LEN, None, None, 0), (_JGE, None, "accept", p + i + 5)]  # long enough, else pass
    for off, byte in _HEAD:  # python-can's layout, else pass
        asm += [(_LD_B, None, None, p + off), (_JEQ, None, "accept", byte)]
    asm += [(_LD_B, None, None, p + i),
            (_JGE, None, "compare", 0x80),  # a positive fixint is the ID itself
            (_JEQ, None, "u16", 0xCC), (_LD_B, None, None, p + i + 1), (_JA, None, None, "compare")]
    labels = {"u16": len(asm)}
    asm += [(_JEQ, None, "u32", 0xCD), (_LD_H, None, None, p + i + 1), (_JA, None, None, "compare")]
    labels["u32"] = len(asm)
    asm += [(_JEQ, None, "accept", 0xCE), (_LD_W, None, None, p + i + 1)]
    labels["compare"] = len(asm)
    asm += [(_JEQ, "accept", None, w) for w in wanted]
    asm += [(_RET, None, None, _DROP)]
    labels["accept"] = len(asm)
    asm += [(_RET, None, None, _ACCEPT)]

    def rel(at: int, label: str | None) -> int:
        return 0 if label is None else labels[label] - at - 1

    return [(code, rel(at, jt), rel(at, jf), rel(at, k) if isinstance(k, str) else k)
            for at, (code, jt, jf, k) in enumerate(asm)]


def run_filter(prog: list[Insn], packet: bytes) -> bool:
    """Whether ``prog`` passes ``packet`` (the UDP header and payload): the kernel's
    semantics for the instructions :func:`program` uses (a load past the end drops)."""
    a, pc = 0, 0
    while True:
        code, jt, jf, k = prog[pc]
        if code == _RET:
            return k != 0
        if code == _LD_LEN:
            a = len(packet)
        elif code in (_LD_B, _LD_H, _LD_W):
            n = {_LD_B: 1, _LD_H: 2, _LD_W: 4}[code]
            if k + n > len(packet):
                return False
            a = int.from_bytes(packet[k:k + n], "big")
        elif code == _JA:
            pc += k
        elif code in (_JEQ, _JGE):
            hit = a == k if code == _JEQ else a >= k
            pc += jt if hit else jf
        else:
            raise ValueError(f"instruction {code:#x}: not used by this filter")
        pc += 1


def layout_holds(prog: list[Insn], ids: Iterable[int]) -> bool:
    """The installed python-can packs each of ``ids`` (both frame formats where they fit)
    where ``prog`` reads it: each passes, and an ID not among them is dropped."""
    from can.interfaces.udp_multicast.utils import pack_message

    wanted = {int(i) & 0x1FFF_FFFF for i in ids}
    header = bytes(PAYLOAD)
    now = time.time()

    def passes(i: int, ext: bool) -> bool:
        msg = can.Message(timestamp=now, arbitration_id=i, is_extended_id=ext, data=bytes(8))
        return run_filter(prog, header + pack_message(msg))

    for i in wanted:
        for ext in (False, True) if i <= 0x7FF else (True,):
            if not passes(i, ext):
                return False
    other = next(i for i in range(0x7FF, -1, -1) if i not in wanted)  # < MAX_IDS are wanted
    return not passes(other, False)


def _socket_of(bus: Any) -> socket.socket | None:
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    return sock if isinstance(sock, socket.socket) else None


def attach(bus: can.BusABC, ids: Iterable[int]) -> bool:
    """Drop, in the kernel, the python-can frames of ``bus`` whose IDs are not in ``ids``;
    returns whether the filter is attached (False: not a udp_multicast bus, not Linux, or the
    installed python-can packs frames differently; the bus then filters in software only)."""
    from can.interfaces.udp_multicast import UdpMulticastBus

    if not isinstance(bus, UdpMulticastBus) or not sys.platform.startswith("linux"):
        return False
    sock = _socket_of(bus)
    ids = list(ids)
    try:
        prog = program(ids)
    except ValueError:
        return False
    if sock is None or not layout_holds(prog, ids):
        return False
    insns = (ctypes.c_uint64 * len(prog))(*(
        int.from_bytes(struct.pack("=HBBI", *i), sys.byteorder) for i in prog))
    fprog = struct.pack("HL", len(prog), ctypes.addressof(insns))
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_ATTACH_FILTER, fprog)
    except OSError:
        return False
    return True
