"""Shared plumbing of the node commands (``bench sim``, ``bench control``, ``bench run``).

- :class:`StopFlag`: SIGINT/SIGTERM set a flag the node loops poll (no exception in the middle of
  an MCAP write); a second signal while stopping is ignored. A node started by ``bench run``
  (:data:`PARENT_ENV` set) also gets SIGTERM when ``bench run`` dies, even by SIGKILL: no
  orphaned node ticks on (Linux ``PR_SET_PDEATHSIG``).
- :func:`add_node_arguments` / :func:`open_node_bus`: the bus options and the node's bus;
  :func:`bus_description`: the bus as JSON and as one line.
- :func:`run_folder`, :func:`write_json`: the run folder and its JSON files.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from types import FrameType
from typing import Any

from bridge.bus import (
    UDP_GROUP_IPV4,
    NodeBus,
    bus_echoes_own_frames,
    node_receive_ids,
    subscribe,
)
from bridge.bus_args import add_bus_arguments, bus_from_args
from bridge.codec import Codec
from bridge.faults import wrap_bus
from tools.checks import bus_reaches_peers
from tools.errors import BenchError
from tools.nodeguard import check_faults

#: Set by ``bench run`` in its nodes' environment: its own process ID.
PARENT_ENV = "SUSPENSION_BENCH_PARENT_PID"
_PR_SET_PDEATHSIG = 1


def stop_with_parent(environ: dict[str, str] | None = None) -> bool:
    """Ask for SIGTERM when the process of :data:`PARENT_ENV` ends; False when it already
    has (this process was reparented), True otherwise (also: no parent named, not Linux)."""
    env = os.environ if environ is None else environ
    text = env.get(PARENT_ENV, "")
    if not text.isdigit() or not sys.platform.startswith("linux"):
        return True
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    return os.getppid() == int(text)  # checked after prctl: a death before it is seen here


class StopFlag:
    """Set by SIGINT/SIGTERM (installed by :meth:`install`); ``bool(flag)`` says stop."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def install(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)
        if not stop_with_parent():
            self.signal = signal.SIGTERM  # bench run is gone already
        return self

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.signal is None:
            self.signal = signum

    def __call__(self) -> bool:
        return self.signal is not None

    def __bool__(self) -> bool:
        return self.signal is not None


def add_node_arguments(p: argparse.ArgumentParser) -> None:
    """Bus options (:func:`bridge.bus_args.add_bus_arguments`) plus ``--rate``, ``--clock``,
    ``--realtime``, ``--mcap-decoded``."""
    add_bus_arguments(p)
    p.add_argument("--rate", type=float, default=500.0, metavar="HZ",
                   help="tick rate (default 500, up to 2000)")
    p.add_argument("--clock", default="realtime", choices=("realtime", "lockstep"),
                   help="realtime (fixed rate) or lockstep (advance on the answer)")
    p.add_argument("--realtime", action="store_true",
                   help="run the loop under SCHED_FIFO (needs root/CAP_SYS_NICE; else ignored)")
    p.add_argument("--mcap-decoded", action=argparse.BooleanOptionalAction, default=True,
                   help="MCAP: also log each frame's decoded signals (/can/decoded/<Message>, "
                   "decoded by the writer process, not the loop; default on; "
                   "--no-mcap-decoded: frames raw with their E2E verdict only)")


def check_rate(rate: float) -> float:
    if not (math.isfinite(rate) and 10.0 <= rate <= 2000.0):
        raise BenchError(f"--rate {rate!r}: expected 10 .. 2000 Hz")
    return float(rate)


def open_node_bus(args: argparse.Namespace, codec: Codec,
                  on_fault: Callable[[Any], None] | None = None,
                  receive_ids: Iterable[int] | None = None) -> NodeBus:
    """The bus of ``args`` wrapped for ``codec.node`` (own frames dropped); with ``--faults``
    (:mod:`tools.nodeguard`) inside a seeded :class:`bridge.faults.FaultyBus`.

    The bus receives only ``receive_ids`` (default: the DBC messages the node receives,
    :func:`bridge.bus.node_receive_ids`) through python-can filters: in the kernel on socketcan
    (and on udp_multicast, :mod:`bridge.udp_filter`), in software elsewhere. Injected faults act
    after the filter (they are the node's view).
    """
    spec = check_faults(getattr(args, "faults", None))
    bus_reaches_peers(args)
    try:
        bus = bus_from_args(args)
    except Exception as exc:  # BusOpenError and friends: one line
        raise BenchError(str(exc)) from None
    enlarge_receive_buffer(bus)
    subscribe(bus, node_receive_ids(codec) if receive_ids is None else receive_ids)
    echoes = bus_echoes_own_frames(bus)
    return NodeBus.for_node(wrap_bus(bus, spec, on_fault), codec, echoes=echoes)


def enlarge_receive_buffer(bus: Any, size: int = 8 << 20) -> int | None:
    """Give a udp_multicast or socketcan bus a ``size``-byte receive buffer; returns what the
    kernel set.

    Three nodes each receive every frame (~5,500 frames/s at 500 Hz); the default buffer holds
    ~30 ms of them (udp; socketcan ~300 frames), so a node preempted longer, or a monitor busy
    redrawing, loses frames. SO_RCVBUFFORCE (root) goes past ``net.core.rmem_max``; else
    SO_RCVBUF up to it. Other interfaces: nothing (None).
    """
    import socket

    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    if sock is None and type(bus).__name__ == "SocketcanBus":
        sock = getattr(bus, "socket", None)
    if sock is None:
        return None
    # Python 3.11's socket module lacks the name; 33 is its Linux value
    force = getattr(socket, "SO_RCVBUFFORCE", 33 if sys.platform.startswith("linux") else None)
    for opt in (force, socket.SO_RCVBUF):
        if opt is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, opt, size)
            break
        except OSError:
            continue
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


class BusInfo(dict[str, Any]):
    """An open bus's ``{"interface", "channel"[, "port"]}`` (plain JSON), printed on one line
    the way python-can users write it: ``udp_multicast 239.74.163.2:43113``, ``socketcan vcan0``.
    """

    def __str__(self) -> str:
        port = self.get("port")
        return f"{self['interface']} {self['channel']}" + ("" if port is None else f":{port}")

    def __reduce__(self) -> tuple[Any, ...]:  # pickled (to a log writer process) as a dict
        return (dict, (dict(self),))


def bus_description(bus: Any) -> BusInfo:
    """:class:`BusInfo` of an open bus (a python-can bus, or one wrapped in any of
    :class:`~bridge.guardbus.GuardBus`, :class:`~bridge.bus.NodeBus` and
    :class:`~bridge.faults.FaultyBus`)."""
    inner = bus
    for _ in range(4):  # our wrappers keep the bus they wrap as .bus or .inner
        wrapped = getattr(inner, "bus", None) or getattr(inner, "inner", None)
        if wrapped is None or wrapped is inner:
            break
        inner = wrapped
    if type(inner).__name__ == "UdpMulticastBus":
        mc = getattr(inner, "_multicast", None)
        port, group = getattr(mc, "port", None), getattr(mc, "group", None)
        return BusInfo(interface="udp_multicast", channel=str(group or UDP_GROUP_IPV4),
                       port=port)
    if type(inner).__name__ == "VirtualBus":  # its .channel is the list of receive queues
        return BusInfo(interface="virtual", channel=str(getattr(inner, "channel_id", "")))
    iface = getattr(inner, "interface", None) or _interface_name(inner)
    channel = getattr(inner, "channel", None)
    if not isinstance(channel, str | int):
        channel = getattr(inner, "channel_info", "") or ""
    return BusInfo(interface=str(iface), channel=str(channel))


def _interface_name(bus: Any) -> str:
    """python-can's interface name of a bus class (``SocketcanBus`` -> ``socketcan``)."""
    import can

    cls = type(bus)
    for name, (module, cls_name) in can.interfaces.BACKENDS.items():
        if cls_name == cls.__name__ and cls.__module__.startswith(module):
            return name
    return cls.__name__


def run_folder(out: str | None, root: str | Path = "runs") -> Path:
    """``--out DIR`` or ``runs/<timestamp>`` (created)."""
    path = Path(out) if out else Path(root) / time.strftime("%Y%m%d-%H%M%S")
    path.mkdir(parents=True, exist_ok=True)
    return path


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (NaN/inf as null); ``-`` for stdout.

    Atomic: written beside ``path`` and renamed over it, so a full disk leaves the old file or
    none, never a truncated one (the ``OSError`` is raised after the partial file is removed).
    """
    text = json.dumps(_clean(data), indent=2, default=float)
    if str(path) == "-":
        sys.stdout.write(text + "\n")
        sys.stdout.flush()
        return
    write_atomic(Path(path), (text + "\n").encode("utf-8"))


class SpaceReserve:
    """Disk space held for a file written at the end (a full disk still gets its summary).

    ``nbytes`` allocated at once (``posix_fallocate``) in a hidden file beside ``path``;
    :meth:`release` frees it just before the file is written. Where the file system cannot
    allocate (or ``path`` is ``-``/None) nothing is held.
    """

    def __init__(self, path: str | Path | None, nbytes: int = 256 << 10) -> None:
        self.file: Path | None = None
        if path is None or str(path) == "-":
            return
        target = Path(path)
        spare = target.with_name(f".{target.name[:200]}.reserve")
        try:
            fd = os.open(spare, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        except OSError:
            return
        try:
            os.posix_fallocate(fd, 0, nbytes)
            self.file = spare
        except OSError:
            spare.unlink(missing_ok=True)
        finally:
            os.close(fd)

    def release(self) -> None:
        if self.file is not None:
            self.file.unlink(missing_ok=True)
            self.file = None

    @staticmethod
    def clean(folder: Path) -> None:
        """Remove what killed processes held in ``folder``."""
        for spare in folder.glob(".*.reserve"):
            spare.unlink(missing_ok=True)


def write_atomic(path: Path, data: bytes) -> None:
    """``data`` into ``path`` through a temporary file in the same folder and a rename."""
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
