"""A node's receive path on python-can's ``udp_multicast`` bus, without the frames it drops.

Every frame on the udp bus reaches every socket, the sender's own included: a controller
receives its four ``ACT_*`` back each tick, the plant its ``IMU_*``. Through ``bus.recv`` each
costs a ``select``, the ``msgpack`` unpack, a checked :class:`can.Message`, python-can's filter
loop and then :class:`bridge.bus.NodeBus`'s own-frame test, only to be dropped: half the frames
a node read were its own, and the receive stage was the largest of both loops (docs/bench.md).

:class:`UdpReceiver` reads the socket python-can opened, the way python-can does (the same
datagram format through ``msgpack``, the kernel's ``SO_TIMESTAMPNS`` receive time, the same
filter rule), but tries the read first and waits in ``select`` only when nothing is queued, and
looks at the ID before it builds a message: a frame of one of ``drop_ids`` (the node's own) or
one the bus's filters reject costs one unpack. Frames it keeps are built as python-can builds
them (``check=True``). Written by hand because python-can has no hook between the datagram and
the message; it is used only on a plain ``UdpMulticastBus`` that gives nanosecond timestamps.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from collections.abc import Iterable
from typing import Any

import can
import msgpack

_EXTENDED = 0x8000_0000
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


def _matches(filters: list[dict[str, Any]] | None, ident: int, extended: bool) -> bool:
    """python-can's ``BusABC._matches_filters`` rule for one ID."""
    if filters is None:
        return True
    for f in filters:
        if "extended" in f and f["extended"] != extended:
            continue
        if (f["can_id"] ^ ident) & f["can_mask"] == 0:
            return True
    return False


class UdpReceiver:
    """``recv(timeout)`` of a python-can ``UdpMulticastBus`` that skips ``drop_ids`` cheaply.

    Parameters
    ----------
    bus : can.interfaces.udp_multicast.UdpMulticastBus
    drop_ids : iterable of int
        IDs (extended with bit 31 set) never returned; each one dropped counts in ``dropped``.

    Raises
    ------
    ValueError
        The bus is not one this reader can read (:func:`usable`).
    """

    def __init__(self, bus: Any, drop_ids: Iterable[int] = ()) -> None:
        if not usable(bus):
            raise ValueError(f"{type(bus).__name__}: expected a udp_multicast bus with "
                             "nanosecond timestamps")
        mc = bus._multicast
        self.bus = bus
        self._sock: socket.socket = mc._socket
        self._size, self._anc = int(mc.max_buffer), int(mc.received_ancillary_buffer_size)
        self._ts = struct.Struct(mc.received_timestamp_struct)
        self._fd_ok = bool(getattr(bus, "protocol", None) == can.CanProtocol.CAN_FD)
        self.drop_ids = frozenset(drop_ids)
        self.dropped = 0  # frames of drop_ids
        self._keep: dict[int, bool] = {}
        self._filters: Any = None

    def _wanted(self, key: int, ident: int, extended: bool) -> bool:
        filters = self.bus.filters
        if filters is not self._filters:  # set_filters() since: decide again
            self._filters, self._keep = filters, {}
        keep = self._keep.get(key)
        if keep is None:
            keep = self._keep[key] = _matches(filters, ident, extended)
        return keep

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame not dropped, or None after ``timeout`` s (None: wait for ever)."""
        sock, deadline = self._sock, None
        while True:
            try:
                raw, anc, _, _ = sock.recvmsg(self._size, self._anc, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError, TimeoutError):
                remaining = None
                if timeout is not None:
                    now = time.monotonic()
                    if deadline is None:
                        deadline = now + timeout
                    remaining = deadline - now
                    if remaining <= 0:
                        return None
                try:
                    ready, _, _ = select.select([sock], [], [], remaining)
                except OSError as exc:
                    raise can.CanOperationError(
                        f"Failed to wait for IP/UDP socket: {exc}") from exc
                if not ready and deadline is not None and time.monotonic() >= deadline:
                    return None
                continue
            except OSError as exc:
                raise can.CanOperationError(f"failed to read the udp socket: {exc}") from exc
            msg = self._message(raw, anc)
            if msg is not None:
                return msg

    def _message(self, raw: bytes, anc: list[tuple[int, int, bytes]]) -> can.Message | None:
        try:
            fields = msgpack.unpackb(raw, raw=False)
            ident, extended = fields["arbitration_id"], fields["is_extended_id"]
        except Exception as exc:
            raise can.CanOperationError("could not unpack received message") from exc
        key = ident | (_EXTENDED if extended else 0)
        if key in self.drop_ids:
            self.dropped += 1
            return None
        if not self._wanted(key, ident, extended):
            return None
        if len(anc) != 1 or anc[0][0] != socket.SOL_SOCKET or anc[0][1] != _SO_TIMESTAMPNS:
            raise can.CanOperationError("received control message type that was not requested")
        seconds, nanoseconds = self._ts.unpack(anc[0][2])
        fields["timestamp"] = seconds + nanoseconds * 1.0e-9
        try:
            msg = can.Message(check=True, **fields)
        except Exception as exc:
            raise can.CanOperationError("could not unpack received message") from exc
        if msg.is_fd and not self._fd_ok:
            return None
        return msg


def usable(bus: Any) -> bool:
    """True for a plain python-can ``UdpMulticastBus`` with nanosecond receive timestamps."""
    try:
        from can.interfaces.udp_multicast import UdpMulticastBus
    except ImportError:  # pragma: no cover - python-can without the interface
        return False
    mc = getattr(bus, "_multicast", None)
    return (type(bus) is UdpMulticastBus and mc is not None
            and bool(getattr(mc, "timestamp_nanosecond", False))
            and hasattr(mc, "_socket") and hasattr(mc, "max_buffer"))
