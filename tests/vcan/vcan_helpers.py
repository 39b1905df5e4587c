"""Small helpers shared by the SocketCAN tests (the fixtures are in conftest.py)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import can

HERE = Path(__file__).resolve().parent
PEER = HERE / "peer.py"


def have_iface(name: str) -> bool:
    """True when the network interface ``name`` exists here."""
    return Path("/sys/class/net", name).exists()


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
