"""What a node command does when its MCAP log or its stats file cannot be written.

A node whose MCAP writer died (killed, disk full, pipe broken) stops: its loop's stop test
(:class:`LogWatch`) turns true within a tick of :attr:`bridge.mcap_proc.ProcessLog.failed`, the
node's own ``finally`` puts the forces to zero, and the command says so in one line and exits
with :data:`EXIT_LOG_FAILED`. Running on with no record would make every result of the run
unverifiable. :func:`close_log` and :func:`write_stats` finish the log and the ``--stats``
file without a traceback whatever the disk does (the stats go into space held since the start,
:class:`tools.runfiles.SpaceReserve`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from bridge.mcap_proc import McapWriterError, ProcessLog
from tools.runfiles import SpaceReserve, write_json

#: Exit code of a node whose log or stats file could not be written.
EXIT_LOG_FAILED = 5


class LogWatch:
    """``should_stop()`` of a node loop: ``stop()`` or the MCAP writer failed.

    Parameters
    ----------
    stop : callable
        The command's own stop test (signals, duration).
    log : ProcessLog or None
        The node's MCAP log (nothing to watch when None or an in-process logger).
    """

    def __init__(self, stop: Callable[[], bool], log: Any) -> None:
        self._stop = stop
        self._log = log if isinstance(log, ProcessLog) else None
        self.failure: str | None = None

    def __call__(self) -> bool:
        if self._log is not None and self.failure is None:
            self.failure = self._log.failed
        return self.failure is not None or self._stop()


def say(node: str, text: str) -> None:
    """One line on stderr, flushed: ``bench <node>: <text>``."""
    print(f"bench {node}: {text}", file=sys.stderr, flush=True)


def close_log(log: ProcessLog | None, stats: dict[str, Any]) -> str | None:
    """Close ``log`` (its summary into ``stats["mcap"]``); the failure in one line, or None."""
    if log is None:
        return None
    why = None
    try:
        log.close()
    except McapWriterError as exc:
        why = str(exc)
    stats["mcap"] = log.summary()
    if why is not None:
        stats["mcap"]["error"] = why
    return why


def write_stats(node: str, path: str | None, stats: dict[str, Any],
                reserve: SpaceReserve | None = None) -> bool:
    """Write the ``--stats`` JSON (atomically) into the space ``reserve`` held for it; False,
    after one line on stderr, if it failed."""
    if reserve is not None:
        reserve.release()
    if not path:
        return True
    try:
        write_json(path, stats)
    except OSError as exc:
        say(node, f"cannot write --stats {path}: {exc.strerror or exc}")
        return False
    return True
