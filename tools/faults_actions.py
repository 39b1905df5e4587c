"""What ``bench faults`` does to a node mid test: kill its MCAP writer, fill its disk.

The disk-full case puts the node's MCAP on a :data:`DISK_SIZE` tmpfs of its own and fills it
from this process half-way through the road test, as another program taking the space would:
the node's next chunk fails with ENOSPC. Mounting needs root in a private mount namespace
(``scripts/hostlocal``), so the host's own disks are never filled; elsewhere the case is
skipped and says why.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from pathlib import Path

DISK_SIZE = "64m"


def mount_small_disk(path: Path) -> str | None:
    """Mount a :data:`DISK_SIZE` tmpfs at ``path``; the reason when it cannot be done here
    (root in a private mount namespace only: ``scripts/hostlocal`` makes one)."""
    if os.geteuid() != 0 or os.environ.get("SUSPENSION_BENCH_NETNS") != "1":
        return "needs root inside scripts/hostlocal's private mount namespace"
    path.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={DISK_SIZE}", "tmpfs",
                           str(path)], capture_output=True, text=True, check=False)
    return None if done.returncode == 0 else f"mount tmpfs: {done.stderr.strip()}"


def fill_disk(path: Path) -> int:
    """Fill the file system of ``path`` (the case's tmpfs) to the last byte; returns bytes."""
    n = 0
    with contextlib.suppress(OSError), (path / "filler").open("wb", buffering=0) as fh:
        chunk = bytes(1 << 20)
        while True:
            n += fh.write(chunk)
    with contextlib.suppress(OSError), (path / "filler2").open("wb", buffering=0) as fh:
        while True:  # the last partial megabyte
            n += fh.write(bytes(4096))
    return n


def kill_writer(proc: subprocess.Popen[bytes]) -> bool:
    """SIGKILL the MCAP writer process (``python -m bridge.mcap_proc``) of node ``proc``."""
    try:
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    except OSError:
        return False
    for child in children:
        with contextlib.suppress(OSError):
            cmd = Path(f"/proc/{child}/cmdline").read_bytes()
            if b"bridge.mcap_proc" in cmd:
                os.kill(int(child), signal.SIGKILL)
                return True
    return False
