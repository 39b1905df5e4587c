"""One child process that runs a node's slow jobs (identification, design) off its loop.

A job is a picklable callable without arguments (a :func:`functools.partial` of a
module-level function); its result (or its error, as one line) comes back over a socket, and
the loop asks for it without blocking. The child, ``python -m controller.worker``, is a fresh
interpreter (no copy of the node's threads or locks), imports ``warm`` modules before the
first job (the rig's wait, not the campaign's end, pays for scipy and python-control), leaves
SCHED_FIFO for the normal policy at ``nice`` below it, and exits when the node exits or dies.
In a thread of the node the design's seconds of Python bytecode held its GIL and delayed the
loop's answers by more than a tick.

Written by hand: :mod:`multiprocessing`'s and :mod:`concurrent.futures`' spawned children
import the caller's ``__main__`` again (a user's script without a ``__main__`` guard would
start its bench twice), and a process pool joins a running job when the interpreter exits. The
framing is :class:`multiprocessing.connection.Connection`'s, over a socket pair; a helper
thread of the node sends the job and waits for the reply, so the loop never blocks on the
socket (the child runs at a lower priority and may be slow to read or finish writing).
"""

from __future__ import annotations

import contextlib
import importlib
import os
import pickle
import queue
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from multiprocessing.connection import Connection
from typing import Any

from bridge.clock import follow_main_priority
from bridge.errors import BenchError

#: Niceness the child adds to the node's: it yields the cores to the loops of both nodes.
CHILD_NICE = 10
#: How often the child checks that the node is alive, s.
_PARENT_POLL_S = 0.5


class JobError(BenchError):
    """A job raised in the child, or the child died; the message is one line."""


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _leave_realtime(nice: int) -> None:
    with contextlib.suppress(OSError, AttributeError):  # not Linux: keep what it has
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    with contextlib.suppress(OSError):
        os.nice(nice)


def _exit_with(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_PARENT_POLL_S)
    os._exit(0)


def _serve(conn: Connection, parent: int, warm: tuple[str, ...], nice: int) -> None:
    _leave_realtime(nice)
    threading.Thread(target=_exit_with, args=(parent,), daemon=True).start()
    for name in warm:
        importlib.import_module(name)
    while True:
        try:
            data = conn.recv_bytes()
        except (EOFError, OSError):
            return
        try:
            reply: tuple[bool, Any] = (True, pickle.loads(data)())
        except Exception as exc:  # any failure is the job's result, sent back as one line
            reply = (False, _one_line(exc))
        try:
            conn.send(reply)
        except (OSError, ValueError):
            return


class JobProcess:
    """The child process and its pipe (see the module docstring).

    Parameters
    ----------
    warm : iterable of str
        Modules the child imports before it serves.
    nice : int
        Niceness added to the child's (the node's loops run first).
    """

    def __init__(self, warm: Iterable[str] = (), nice: int = CHILD_NICE) -> None:
        mine, theirs = socket.socketpair()
        try:
            cmd = [sys.executable, "-m", "controller.worker", str(theirs.fileno()),
                   str(os.getpid()), str(int(nice)), *warm]
            self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL,
                                          pass_fds=(theirs.fileno(),), start_new_session=True)
        finally:
            theirs.close()
        self._conn = Connection(mine.detach())
        self._jobs: queue.SimpleQueue[tuple[Callable[[], Any], bool] | None] = queue.SimpleQueue()
        self._done = threading.Event()
        self._busy = False
        self._reply: tuple[bool, Any] | BaseException | None = None
        # Sends each job and waits for its reply; daemon: an exit does not wait for a job.
        self._io = threading.Thread(target=self._serve_jobs, name="controller-jobs", daemon=True)
        self._io.start()

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self._proc.pid

    @property
    def busy(self) -> bool:
        """A job was submitted and its result not yet taken."""
        return self._busy

    def submit(self, job: Callable[[], Any], build: bool = False) -> None:
        """Send ``job`` to the child (one at a time).

        ``build``: ``job()`` returns the job, and the helper thread calls it (preparing a job
        is then no work of the caller's tick either; it must not touch what the caller
        changes meanwhile).
        """
        if self._busy:
            raise RuntimeError("JobProcess.submit: a job is still running")
        self._busy = True
        self._done.clear()
        self._jobs.put((job, build))

    def _serve_jobs(self) -> None:
        follow_main_priority()  # it holds the GIL while it (un)pickles: not preemptible
        while (item := self._jobs.get()) is not None:
            job, build = item
            try:
                if build:
                    job = job()
            except Exception as exc:  # the job's own failure, as the child would report it
                self._reply = (False, _one_line(exc))
                self._done.set()
                continue
            try:
                self._conn.send(job)
                self._reply = self._conn.recv()
            except Exception as exc:  # the child gone, or a job that does not pickle
                self._reply = exc
            self._done.set()

    def result(self, timeout: float | None = 0.0) -> tuple[bool, Any]:
        """``(True, value)`` once the job ended, ``(False, None)`` while it runs (``timeout``
        s of waiting; None: until it ends).

        Raises
        ------
        JobError
            The job raised (its message) or the child died.
        """
        if not self._busy:
            raise RuntimeError("JobProcess.result: no job submitted")
        if not (self._done.is_set() or (timeout != 0.0 and self._done.wait(timeout))):
            return False, None
        self._busy, reply, self._reply = False, self._reply, None
        if isinstance(reply, EOFError | OSError) or reply is None:
            why = str(reply or "") or "end of input"
            raise JobError(f"the job process is gone ({why}, exit code {self._proc.poll()})")
        if isinstance(reply, BaseException):
            raise JobError(f"the job could not be sent: {type(reply).__name__}: {reply}")
        ok, value = reply
        if not ok:
            raise JobError(value)
        return True, value

    def close(self) -> None:
        """Stop the child (a running job is abandoned)."""
        if self._proc.poll() is None:
            self._proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._proc.wait(1.0)
        self._jobs.put(None)
        self._io.join(1.0)  # the child's end closed: a waiting reply ends at once
        self._conn.close()


def main(argv: list[str]) -> None:
    fd, parent, nice, *warm = argv
    _serve(Connection(int(fd)), int(parent), tuple(warm), int(nice))


if __name__ == "__main__":
    main(sys.argv[1:])
