"""Small helpers shared by the SocketCAN tests (the fixtures are in conftest.py)."""

from __future__ import annotations

import os
import socket
import subprocess
from pathlib import Path

import can

HERE = Path(__file__).resolve().parent
PEER = HERE / "peer.py"


def have_iface(name: str) -> bool:
    """True when the network interface ``name`` exists in this network namespace.

    ``/sys/class/net`` alone can lie: after ``unshare -n`` without remounting sysfs (as in
    ``scripts/hostlocal``) it still lists the parent namespace's links, so ask the kernel too.
    """
    if not Path("/sys/class/net", name).exists():
        return False
    try:
        socket.if_nametoindex(name)
    except OSError:
        return False
    return True


def can_admin() -> bool:
    """True when this process may change links (root; inside vcan-run's guest it is)."""
    return os.geteuid() == 0


def ip(*args: str) -> None:
    """Run ``ip ARGS``; raise with its message when it fails."""
    r = subprocess.run(["ip", *args], capture_output=True, text=True, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)} failed: {r.stderr.strip()}")


def drain(bus: can.BusABC, timeout: float = 0.05) -> list[can.Message]:
    """Every frame waiting on ``bus``, until none arrives for ``timeout`` s."""
    got = []
    while (msg := bus.recv(timeout=timeout)) is not None:
        got.append(msg)
    return got
