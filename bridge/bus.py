"""Opening a CAN bus the python-can way, with the bench's defaults and one-line errors.

:func:`open_bus` honours python-can's configuration (arguments, then the ``CAN_INTERFACE`` /
``CAN_CHANNEL`` / ``CAN_BITRATE`` environment variables, then the config file, all through
``can.util.load_config``). With no interface configured anywhere it picks

- ``socketcan`` on ``vcan0`` when ``/sys/class/net/vcan0`` exists, else
- ``udp_multicast`` on the IPv4 group 239.74.163.2, port 43113, with ``hop_limit=0`` so frames
  never leave the host (see ``docs/bridge-codec.md``; run it under ``scripts/hostlocal`` here).

A udp_multicast bus hands a node its own frames back. :class:`NodeBus` is a thin wrapper that
drops them (see its docstring for the rule). :func:`subscribe` narrows a bus to a node's
receive IDs (:func:`node_receive_ids`) with python-can's ``can_filters``.
"""

from __future__ import annotations

import gc
import logging
import os
import time
from collections import deque
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import can

from bridge import udp_filter
from bridge.errors import BusOpenError

UDP_GROUP_IPV4 = "239.74.163.2"
UDP_PORT = 43113
VCAN_SYSFS = Path("/sys/class/net/vcan0")
VCAN_FIX = "sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0"


def default_interface() -> tuple[str, str]:
    """(interface, channel) used when nothing is configured: vcan0 if present, else UDP."""
    if VCAN_SYSFS.exists():
        return "socketcan", "vcan0"
    return "udp_multicast", UDP_GROUP_IPV4


def configured_interface() -> str | None:
    """Interface named by the environment or a python-can config file, if any."""
    for source in (can.util.load_environment_config(), can.util.load_file_config()):
        value = source.get("interface") or source.get("bustype")
        if value:
            return str(value)
    return None


def _fix_for(interface: str | None, channel: object, exc: BaseException) -> tuple[str, str]:
    """(reason, fix) for a failed open, from the interface and the exception."""
    text = str(exc) or type(exc).__name__
    errno = getattr(exc, "errno", None)
    low = text.lower()
    if interface not in can.VALID_INTERFACES:
        return text, f"use one of python-can's interfaces {sorted(can.VALID_INTERFACES)}"
    if interface == "udp_multicast":
        if "msgpack" in low:
            return text, "pip install 'python-can[multicast]'"
        if errno == 19 or "no such device" in low:
            return text, (
                "no multicast route: run under scripts/hostlocal (it adds 224.0.0.0/4 on lo in a"
                " private namespace), or add a multicast route on your machine"
            )
        if ":" in str(channel):
            return text, f"use an IPv4 group such as {UDP_GROUP_IPV4} (IPv6 groups fail on lo)"
        return text, "check the multicast group (-c) and port, and that no firewall blocks it"
    if interface == "socketcan":
        if errno == 97 or "address family not supported" in low:
            return text, (
                "this kernel has no SocketCAN (CONFIG_CAN): use -i udp_multicast, or run under"
                " scripts/vcan-run"
            )
        if errno == 19 or "no such device" in low:
            return text, f"create the interface: {VCAN_FIX}"
        if errno == 100 or "network is down" in low:
            return text, f"bring it up: sudo ip link set up {channel}"
        return text, f"check that {channel} exists and is up (ip link show {channel})"
    return text, "check the interface and channel (-i/-c, CAN_INTERFACE/CAN_CHANNEL, can.conf)"


def _no_shutdown_warning(record: logging.LogRecord) -> bool:
    return "not properly shut down" not in record.getMessage()


def given_config(interface: str | None, channel: Any, bitrate: int | None,
           kwargs: dict[str, Any]) -> dict[str, Any]:
    """The config dict handed to ``can.util.load_config``: what is given, plus the bench's
    default interface when nothing (argument, environment, config file) names one."""
    given: dict[str, Any] = {k: v for k, v in kwargs.items() if v is not None}
    if interface is not None:
        given["interface"] = interface
    if channel is not None:
        given["channel"] = channel
    if bitrate is not None:
        given["bitrate"] = bitrate
    if interface is None and configured_interface() is None:
        default_iface, default_channel = default_interface()
        given["interface"] = default_iface
        if channel is None:
            given["channel"] = default_channel
    return given


def open_bus(
    interface: str | None = None,
    channel: Any = None,
    bitrate: int | None = None,
    fd: bool = False,
    **kwargs: Any,
) -> can.BusABC:
    """Open a python-can bus with the bench's defaults.

    Parameters
    ----------
    interface, channel, bitrate : optional
        As for ``can.Bus``; None means "from the python-can configuration, else the default"
        (:func:`default_interface`).
    fd : bool
        Open for CAN FD frames.
    **kwargs
        Passed to ``can.Bus`` (e.g. ``port``, ``hop_limit``, ``data_bitrate``).

    Raises
    ------
    BusOpenError
        One line naming interface, channel, reason and fix.
    """
    for name, value in (("bitrate", bitrate), ("data bitrate", kwargs.get("data_bitrate"))):
        if value is not None and not (isinstance(value, int) and 0 < value <= 10_000_000):
            raise BusOpenError(interface, channel, f"{name} {value!r} bit/s is impossible",
                               "give the bus's nominal bitrate, e.g. -b 500000 (at most 1 Mbit/s "
                               "classic), and an FD data bitrate up to 10 Mbit/s")
    given = given_config(interface, channel, bitrate, kwargs)
    try:
        config = dict(can.util.load_config(config=given))
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError) as exc:
        iface = given.get("interface")
        reason, fix = _fix_for(str(iface) if iface else None, given.get("channel"), exc)
        raise BusOpenError(iface, given.get("channel"), reason, fix) from None
    iface = config.get("interface")
    if iface == "udp_multicast":
        if config.get("channel") is None:
            config["channel"] = UDP_GROUP_IPV4
        config.setdefault("hop_limit", 0)
    config["fd"] = bool(fd or config.get("fd", False))
    # python-can warns "<Bus> was not properly shut down" when it frees a bus whose constructor
    # failed: noise under the one-line error, so only that warning is dropped, only meanwhile.
    bus_log = logging.getLogger("can.bus")
    bus_log.addFilter(_no_shutdown_warning)
    try:
        try:
            return can.Bus(**config)
        except (can.CanError, OSError, RuntimeError, ImportError, ValueError, TypeError) as exc:
            reason, fix = _fix_for(iface, config.get("channel"), exc)
            exc.__traceback__ = None  # frees the half-built bus now
        gc.collect()
    finally:
        bus_log.removeFilter(_no_shutdown_warning)
    raise BusOpenError(iface, config.get("channel"), reason, fix) from None


def bus_echoes_own_frames(bus: can.BusABC) -> bool:
    """True for buses that hand a node its own sent frames back (udp_multicast)."""
    try:
        from can.interfaces.udp_multicast import UdpMulticastBus
    except ImportError:  # pragma: no cover - python-can without the interface
        return False
    return isinstance(bus, UdpMulticastBus) or bool(getattr(bus, "receive_own_messages", False))


def _key(msg: can.Message) -> int:
    return msg.arbitration_id | (0x8000_0000 if msg.is_extended_id else 0)


def node_receive_ids(codec: Any) -> frozenset[int]:
    """IDs of the messages ``codec.node`` receives per the DBC (extended IDs with bit 31 set).

    Empty for a passive codec (``node=None``): a monitor wants everything.
    """
    node = codec.node
    if node is None:
        return frozenset()
    return frozenset(
        s.frame_id | (0x8000_0000 if s.is_extended_id else 0)
        for s in codec.specs.values()
        if node in s.receivers
    )


def receive_filters(ids: Iterable[int]) -> list[dict[str, Any]]:
    """python-can ``can_filters`` passing exactly ``ids`` (bit 31 set = extended ID).

    Each filter names its frame format, so a standard 0x10 does not pass an extended 0x10.
    """
    out: list[dict[str, Any]] = []
    for key in sorted(set(ids)):
        ext = bool(key & 0x8000_0000)
        out.append({"can_id": key & 0x1FFF_FFFF, "can_mask": 0x1FFF_FFFF if ext else 0x7FF,
                    "extended": ext})
    return out


_DRAIN_MAX = 10_000  # frames read off a just-subscribed bus at most (a flood cannot hold it)


def subscribe(bus: can.BusABC, ids: Iterable[int]) -> list[dict[str, Any]] | None:
    """Let ``bus`` receive only the frames with these IDs; returns the filters set.

    python-can installs them in the kernel on socketcan (``CAN_RAW_FILTER``: other frames never
    reach the process) and in the adapter or driver where it can; elsewhere (virtual) its
    ``recv`` drops the other frames in software. On udp_multicast a socket filter drops them in
    the kernel too (:func:`bridge.udp_filter.attach`), python-can's software filter after it.
    No IDs: nothing is changed (None), the bus receives everything.

    What the bus queued before the filters were in place is discarded: python-can binds a
    socketcan socket before it filters, and frames queued in between would reach the node
    unfiltered. So a node hears what arrives after it subscribed (call this right after opening).
    """
    filters = receive_filters(ids)
    if not filters:
        return None
    bus.set_filters(filters)  # type: ignore[arg-type]
    udp_filter.attach(bus, (f["can_id"] for f in filters))
    for _ in range(_DRAIN_MAX):
        if bus.recv(0.0) is None:
            break
    return filters


class NodeBus:
    """A bus as one node sees it: its own frames are not received back.

    Rule: a frame whose ID only this node sends (``own_ids``, e.g. from the DBC senders) is
    always dropped; on a bus that echoes (:func:`bus_echoes_own_frames`), a frame equal in ID and
    data to one this node sent within ``echo_ttl`` seconds is dropped once (the echo of it).
    Two nodes sending the same ID (POST_* from CONTROLLER or RIG) therefore still hear each
    other: their frames differ in data (E2E counter and CRC) unless they are identical in every
    bit, in which case dropping one copy loses nothing.

    This is a thin layer: ``send`` and ``recv(timeout)`` go straight to the wrapped bus.

    Parameters
    ----------
    bus : can.BusABC
    own_ids : iterable of int
        Arbitration IDs only this node sends (extended IDs with bit 31 set).
    echoes : bool or None
        Whether the bus echoes own frames; None to detect.
    echo_window : int
        At most this many sent frames are remembered.
    echo_ttl : float
        Seconds an unmatched sent frame is remembered.
    """

    def __init__(
        self,
        bus: can.BusABC,
        own_ids: Iterable[int] = (),
        *,
        echoes: bool | None = None,
        echo_window: int = 256,
        echo_ttl: float = 1.0,
    ) -> None:
        self.bus = bus
        self.own_ids = frozenset(own_ids)
        self.echoes = bus_echoes_own_frames(bus) if echoes is None else echoes
        self.echo_ttl = echo_ttl
        self._sent: deque[tuple[float, int, bytes]] = deque(maxlen=echo_window)
        self.dropped_own = 0

    @classmethod
    def for_node(cls, bus: can.BusABC, codec: Any, **kwargs: Any) -> NodeBus:
        """Wrap ``bus`` for ``codec.node``: own IDs are those whose only DBC sender is the node."""
        node = codec.node
        own = [
            s.frame_id | (0x8000_0000 if s.is_extended_id else 0)
            for s in codec.specs.values()
            if node is not None and tuple(s.senders) == (node,)
        ]
        return cls(bus, own, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` (remembered for echo filtering when needed)."""
        self.bus.send(msg, timeout)
        key = _key(msg)
        if self.echoes and key not in self.own_ids:
            self._sent.append((time.monotonic(), key, bytes(msg.data)))

    def _is_own(self, msg: can.Message) -> bool:
        key = _key(msg)
        if key in self.own_ids:
            return True
        if not self._sent:
            return False
        now = time.monotonic()
        while self._sent and now - self._sent[0][0] > self.echo_ttl:
            self._sent.popleft()
        data = bytes(msg.data)
        for i, (_, k, d) in enumerate(self._sent):
            if k == key and d == data:
                del self._sent[i]
                return True
        return False

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Next frame not sent by this node, or None after ``timeout`` seconds."""
        deadline = None if timeout is None else time.monotonic() + timeout
        remaining = timeout
        while True:
            msg = self.bus.recv(remaining)
            if msg is None:
                return None
            if not self._is_own(msg):
                return msg
            self.dropped_own += 1
            if deadline is not None:
                remaining = max(0.0, deadline - time.monotonic())

    def shutdown(self) -> None:
        """Shut the wrapped bus down."""
        self.bus.shutdown()

    def __enter__(self) -> NodeBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def environment_summary() -> str:
    """One line saying which bus :func:`open_bus` would open with no arguments (for logs)."""
    configured = configured_interface()
    if configured:
        return (
            f"configured interface {configured} (CAN_INTERFACE={os.environ.get('CAN_INTERFACE')})"
        )
    iface, chan = default_interface()
    return f"default interface {iface} channel {chan}"
