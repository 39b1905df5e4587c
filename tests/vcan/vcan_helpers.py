"""Small helpers shared by the SocketCAN tests (the fixtures are in conftest.py)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can

from bridge.bus import subscribe

HERE = Path(__file__).resolve().parent
PEER = HERE / "peer.py"
ROOT = HERE.parents[1]
EXT = 0x8000_0000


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


# no message of either DBC profile has these IDs (0x18 extended: IMU_X's number, other format)
FOREIGN = (0x7FF, 0x555, 0x1D, 0x18 | EXT, 0x1ABCDEF | EXT)


class ForeignTraffic:
    """A thread sending the FOREIGN IDs in turn every ``period_s`` s, and one counting them.

    The witness bus passes only the FOREIGN IDs (kernel filter) and is read while the bench
    runs, so its receive buffer never overflows.
    """

    def __init__(self, tx: can.BusABC, witness: can.BusABC, period_s: float = 0.02) -> None:
        self.tx, self.witness, self.period_s = tx, witness, period_s
        subscribe(witness, FOREIGN)
        self.sent = self.seen = 0
        self._stop, self._done = threading.Event(), threading.Event()
        self._threads = [threading.Thread(target=self._send, daemon=True),
                         threading.Thread(target=self._count, daemon=True)]

    def __enter__(self) -> ForeignTraffic:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._threads[0].join(5)
        self._done.set()  # the sender is done: the counter drains what is left, then stops
        self._threads[1].join(5)

    def _send(self) -> None:
        i = 0
        while not self._stop.wait(self.period_s):
            key = FOREIGN[i % len(FOREIGN)]
            try:
                self.tx.send(can.Message(arbitration_id=key & 0x1FFF_FFFF,
                                         is_extended_id=bool(key & EXT),
                                         data=bytes([i & 0xFF]) * 8))
                self.sent += 1
            except can.CanError:  # a full queue under load: the next one goes
                pass
            i += 1

    def _count(self) -> None:
        while True:
            msg = self.witness.recv(0.2)
            if msg is not None:
                self.seen += 1
            elif self._done.is_set():
                return


def run_timed(argv: list[str], timeout: float) -> tuple[subprocess.CompletedProcess[str], str]:
    """Run ``argv``; also return its stderr lines prefixed with the seconds since the start."""
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    lines: list[str] = []
    chunks: list[str] = []

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(f"{time.monotonic() - t0:7.1f} {line.rstrip()}")

    def read_stdout() -> None:
        assert proc.stdout is not None
        chunks.append(proc.stdout.read())

    readers = [threading.Thread(target=f, daemon=True) for f in (read_stderr, read_stdout)]
    for reader in readers:
        reader.start()
    try:
        proc.wait(timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for reader in readers:
        reader.join(5)
    text = "\n".join(lines)
    return subprocess.CompletedProcess(argv, proc.returncode, "".join(chunks), text), text


@dataclass
class VcanRun:
    """One ``bench run`` on vcan0 (the classic profile, with a campaign), shared by tests."""

    proc: subprocess.CompletedProcess[str]
    timeline: str
    wall_s: float
    out: Path
    foreign: ForeignTraffic


def vcan_bench_run(out: Path, tx: can.BusABC, witness: can.BusABC) -> VcanRun:
    """``bench run`` on vcan0 at 100 Hz, lockstep (2 s answer wait), two-period campaign, the
    bumpy road, with :class:`ForeignTraffic` on the channel meanwhile."""
    t0 = time.monotonic()
    with ForeignTraffic(tx, witness) as foreign:
        proc, timeline = run_timed(
            [sys.executable, "-m", "tools.cli", "run", "-i", "socketcan", "-c", "vcan0",
             "--rate", "100", "--clock", "lockstep", "--lockstep-timeout", "2",
             "--campaign-periods", "2", "--roads", "bumpy", "--no-realtime",
             "--start-timeout", "300", "--out", str(out), "--json", "-"], timeout=800)
    return VcanRun(proc, timeline, time.monotonic() - t0, out, foreign)
