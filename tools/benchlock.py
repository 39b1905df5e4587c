"""One bench per bus and per run folder: ``bench run`` refuses to start beside another.

Two benches on one bus mix their frames (each plant answers the other's controller: ticks
missed, corrupt logs, a table of nothing) and two runs in one folder overwrite each other's
files. Before it starts its nodes, ``bench run``:

1. takes a lock for the bus on this host (:func:`lock_bus`: ``flock`` on a file named after the
   network namespace, interface, channel and port), so two runs started at the same moment
   cannot both pass the next step;
2. listens for :data:`PROBE_S` for frames that only a running bench sends (:func:`probe_bus`:
   IMU, actuator, status, command and authentication frames of ``dbc/suspension.dbc``), which
   finds a bench on another host or a lone ``bench sim``/``bench control`` (every node sends a
   status at 10 Hz even when idle);
3. locks its run folder (:func:`lock_folder`: ``flock`` on the folder itself).

Each refusal is a :class:`tools.errors.BenchError` (one line, exit code 2). The locks are held
until :func:`release_locks` or the process ends (the kernel drops them, even after SIGKILL).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import tempfile
import time
from collections import Counter
from pathlib import Path

from bridge.dbc import load_database
from tools.errors import BenchError

#: How long the rig listens for another bench's frames before it starts its nodes, s.
PROBE_S = 1.0
#: Frames only a running bench sends (the nodes' cyclic frames and the rig's commands).
PROBE_MESSAGES = ("IMU_X", "PLANT_FD", "PLANT_Status", "ACT_FL", "CTRL_FD", "CTRL_Status",
                  "BENCH_Command", "POST_FL", "AUTH_PLANT", "AUTH_CTRL", "AUTH_RIG")

_held: list[int] = []  # descriptors of the locks this process holds (closed at exit)


def _flock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def lock_bus(bus_info: dict[str, object], folder: Path | None = None) -> None:
    """Hold this host's lock for the bus ``bus_info`` (:func:`tools.runfiles.bus_description`)
    in this network namespace; BenchError if another run holds it."""
    try:
        netns = str(os.stat("/proc/self/ns/net").st_ino)
    except OSError:
        netns = "-"
    key = f"{netns} {sorted(bus_info.items())}"
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"suspension-bench-bus-{digest}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    if not _flock(fd):
        other = ""
        with contextlib.suppress(OSError):
            other = os.pread(fd, 200, 0).decode(errors="replace").strip()
        os.close(fd)
        raise BenchError(f"bus {bus_info}: another bench run uses it on this host "
                         f"({other or 'pid unknown'}): expected a bus of its own (stop it, or "
                         "pick another channel or --port)")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()}, run folder {folder}".encode(), 0)
    _held.append(fd)


def probe_bus(bus: object, describe: object, seconds: float = PROBE_S) -> None:
    """Listen on ``bus`` (subscribed to :func:`probe_ids`) for ``seconds``; BenchError naming
    what was heard if any frame of a running bench came."""
    ids = {i: n for n, i in probe_ids().items()}
    seen: Counter[str] = Counter()
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(min(left, 0.05))  # type: ignore[attr-defined]
        if msg is not None and msg.arbitration_id in ids and not msg.is_extended_id:
            seen[ids[msg.arbitration_id]] += 1
    if seen:
        heard = ", ".join(f"{n} {name}" for name, n in seen.most_common())
        raise BenchError(f"bus {describe}: another bench is running on it (in {seconds:g} s: "
                         f"{heard} frames): expected a quiet bus (stop it, or pick another "
                         "channel or --port)")


def probe_ids() -> dict[str, int]:
    """Frame ID of each of :data:`PROBE_MESSAGES` (classic and FD profiles), from the DBC."""
    db = load_database()
    return {n: db.get_message_by_name(n).frame_id for n in PROBE_MESSAGES}


def lock_folder(folder: Path) -> None:
    """Hold the lock of the run folder; BenchError if another run writes there."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    if not _flock(fd):
        os.close(fd)
        raise BenchError(f"--out {str(folder)!r}: another bench run is writing there: expected "
                         "a folder of its own")
    _held.append(fd)


def release_locks() -> None:
    """Drop every lock this process holds (the end of a run)."""
    while _held:
        with contextlib.suppress(OSError):
            os.close(_held.pop())
