"""A node's MCAP log written by a child process, so logging costs the node's loop almost nothing.

:class:`ProcessLog` has the methods of :class:`bridge.mcap_log.McapLogger` that the nodes use.
The node's loop only appends ``(op, args)`` to a deque (~0.2 us). A *pump* turns each item into
a tuple of plain values (~1-2 us a frame), pickles a batch and writes it, length-prefixed, to a
non-blocking pipe; while the pipe is full the batches wait as bytes, which the garbage collector
does not walk. The pump is a thread (every ``batch_s``), or, with ``pump="caller"``, the loop
itself calling :meth:`ProcessLog.pump` in its slack after each tick's work: a real-time loop's
choice, since a pump thread holds the node's GIL at moments the loop does not choose. The
writer, ``python -m bridge.mcap_proc`` (:mod:`bridge.mcap_writer`), does the expensive part
(JSON, decoding, the ``mcap`` writer, zstd chunks) in its own process: on another core, and
without holding the node's GIL.

Order is kept (one deque, one pipe). The writer opens no file: the node opens ``path`` (so a bad
path fails at once, in the node, with the usual message) and hands the descriptor over. The
writer runs in its own session and ignores SIGINT: it stops at end of input, which comes when
the node closes the log *or dies*, so a node killed by SIGKILL still leaves a finished MCAP
holding everything that reached the pipe (what was still queued in the node dies with it: at
least ``batch_s`` of records, or what came since the last :meth:`ProcessLog.pump`). When the
node runs under SCHED_FIFO, a pump thread follows it, 9 levels below
(:func:`bridge.clock.follow_main_priority`): it holds the node's GIL, so it must not be
preempted by ordinary processes.

Written by hand: the batching and the pipe protocol are a few lines. ``multiprocessing.Queue``
pickles item by item through a feeder thread and cannot pass an open file descriptor to a
child started with ``spawn``.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pickle
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import IO, Any, NamedTuple

from bridge.clock import follow_main_priority
from bridge.errors import BridgeError

_LEN = struct.Struct("<I")
_F_SETPIPE_SZ = 1031  # Linux fcntl; Python < 3.10 lacks the name


class McapWriterError(BridgeError):
    """The MCAP writer process failed (disk full, killed, ...): the log is incomplete."""


class FrameView(NamedTuple):
    """The attributes of a :class:`can.Message` that the MCAP logger and decoders read."""

    timestamp: float
    arbitration_id: int
    is_extended_id: bool
    is_fd: bool
    bitrate_switch: bool
    error_state_indicator: bool
    is_remote_frame: bool
    is_error_frame: bool
    dlc: int
    data: bytes
    channel: Any


def _frame(msg: Any, direction: str, verdict: str | None) -> tuple[Any, ...]:
    return ("f", msg.timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_fd,
            msg.bitrate_switch, msg.error_state_indicator, msg.is_remote_frame,
            msg.is_error_frame, msg.dlc, bytes(msg.data), msg.channel, direction, verdict)


class ProcessLog:
    """An MCAP log of one node, written by a child process (see the module docstring).

    Parameters
    ----------
    path : str or Path
        Output MCAP file (created or overwritten here, in the caller).
    decoded : bool
        Also write ``/can/decoded/<Message>`` topics, decoded in the writer from the raw frames
        and their verdicts (:mod:`bridge.mcap_decode`); the node's loop does nothing more.
    batch_s : float
        Longest time [s] an item waits in this process before it goes down the pipe.
    flush_s : float
        Longest time [s] the writer holds data back while records flow before it writes a
        chunk to the file (1.25 times it for what came just before the node went quiet): what
        a killed *writer* may lose (a killed node loses none of what reached the pipe). Each
        chunk leaves its index entry (the ``mcap`` package's ``ChunkIndex``, ~620 bytes with
        three channels, measured with :mod:`tracemalloc`) in the writer until the file is
        finished: one chunk a second is 2.2 MB an hour.
    chunk_size : int
        Uncompressed chunk size [bytes] before a chunk is written regardless of time. The
        default is above the ~2.2 MB a second of a 1 kHz plant, so chunks close on time: at
        1 MiB the plant's writer closed three a second and grew 6-8 MB an hour.
    node : str
        The node's name (the ``name`` of its ``/events`` Log messages).
    foxglove_port : int or None
        Also serve every topic live over the Foxglove WebSocket protocol on
        ``127.0.0.1:PORT``, from the writer process (:mod:`bridge.foxglove_live`).
    pump : {"thread", "caller"}
        Who hands the records to the writer: a thread of this object every ``batch_s``
        (default), or the caller, through :meth:`pump` (see it), then :meth:`close`.
    """

    def __init__(self, path: str | Path, *, decoded: bool = False, batch_s: float = 0.005,
                 flush_s: float = 1.0, chunk_size: int = 8 << 20, node: str = "",
                 foxglove_port: int | None = None, pump: str = "thread") -> None:
        if not batch_s > 0 or not flush_s > 0:
            raise ValueError(f"batch_s={batch_s!r}, flush_s={flush_s!r}: expected > 0 s")
        if pump not in ("thread", "caller"):
            raise ValueError(f"pump={pump!r}: expected 'thread' or 'caller'")
        self.path = Path(path)
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            cmd = [sys.executable, "-m", "bridge.mcap_proc", "--fd", str(fd),
                   "--flush", repr(flush_s), "--chunk-size", str(int(chunk_size)),
                   "--name", str(self.path)]
            if decoded:
                cmd.append("--decoded")
            if node:
                cmd += ["--node", node]
            if foxglove_port is not None:
                cmd += ["--foxglove", str(int(foxglove_port))]
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                          pass_fds=(fd,), start_new_session=True)
        finally:
            os.close(fd)
        assert self._proc.stdin is not None
        self._pipe: IO[bytes] = self._proc.stdin
        with contextlib.suppress(OSError):  # 1 MB: ~1 s of a 1 kHz plant's pickled records
            fcntl.fcntl(self._pipe.fileno(), _F_SETPIPE_SZ, 1 << 20)
        self._batch_s = batch_s
        self._q: deque[tuple[Any, ...]] = deque()
        # batches serialised but not yet in the pipe (bytes: the collector never walks them)
        self._out: deque[tuple[memoryview, int]] = deque()
        self._out_items = 0
        self.out_bytes = 0
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.max_backlog = 0
        self.max_out_bytes = 0
        self.sent = 0  # items handed to the writer
        self.dropped = 0  # items discarded after the writer failed
        self._fd = self._pipe.fileno()
        os.set_blocking(self._fd, False)  # a full pipe must not stop the serialising
        self._checked = 0.0  # when the writer's life (and our priority) was last looked at
        self._thread: threading.Thread | None = None
        if pump == "thread":
            self._thread = threading.Thread(target=self._pump_thread, name="mcap-pump",
                                            daemon=True)
            self._thread.start()

    # -- the pump ---------------------------------------------------------------------------
    def pump(self) -> None:
        """Hand what is queued to the writer now, without blocking (``pump="caller"``).

        Call it from the loop's thread in the slack after each tick's work: it costs ~1-2 us a
        queued frame plus one ``pickle.dumps`` and one ``write``, and what it has not handed
        over when the node dies is lost. A no-op with a pump thread."""
        if self._thread is None and not self._stop.is_set():
            self._round(time.monotonic(), follow=False)

    def _pump_thread(self) -> None:
        while True:
            stopping = self._stop.wait(self._batch_s)
            self._round(time.monotonic(), follow=True)
            if stopping and not self._q:
                self._finish()
                return

    def _round(self, now: float, follow: bool) -> None:
        """Serialise everything queued, write what the pipe takes."""
        if now - self._checked > 0.5:
            self._checked = now
            if follow:  # the node may have entered SCHED_FIFO since
                follow_main_priority()
            rc = self._proc.poll()
            if rc is not None and self.error is None:  # died with nothing to write
                self._fail(McapWriterError(f"writer exited (code {rc})"))
        q = self._q
        n = len(q)
        if n and self.error is not None:  # no writer any more: count what cannot be logged
            for _ in range(n):
                q.popleft()
            self.dropped += n
        elif n:
            batch = []
            for _ in range(n):
                item = q.popleft()
                batch.append(_frame(*item[1:]) if item[0] == "f" else item)
            data = pickle.dumps(batch, protocol=pickle.HIGHEST_PROTOCOL)
            self._out.append((memoryview(_LEN.pack(len(data)) + data), n))
            self._out_items += n
            self.out_bytes += _LEN.size + len(data)
            self.max_backlog = max(self.max_backlog, self._out_items)
            self.max_out_bytes = max(self.max_out_bytes, self.out_bytes)
        self._write_out(self._fd)

    def _finish(self) -> None:
        """The end: hand over everything, however long it takes."""
        self._round(time.monotonic(), follow=False)
        os.set_blocking(self._fd, True)
        self._write_out(self._fd)

    def _fail(self, exc: BaseException) -> None:
        """The writer is gone: drop what waits for it (counted) so nothing blocks on it."""
        self.error = exc
        self.dropped += self._out_items
        self._out.clear()
        self._out_items = 0
        self.out_bytes = 0

    @property
    def failed(self) -> str | None:
        """Why the writer stopped taking records (died, disk full, pipe broken), else None.

        Set by the pump at a failed write, or within 0.5 s of the writer's death while nothing
        is written (the pump thread's ``batch_s``, or the caller's next :meth:`pump`): a node
        polls it and goes safe."""
        if self.error is None:
            return None
        rc = self._proc.poll()
        how = ("" if rc is None else f", writer killed by signal {-rc}" if rc < 0
               else f", writer exit code {rc}")
        return f"MCAP writer for {self.path} failed ({self.error}{how})"

    def _write_out(self, fd: int) -> None:
        """Write what the pipe takes now (everything, once ``fd`` is blocking)."""
        out = self._out
        while out and self.error is None:
            view, n = out[0]
            try:
                w = os.write(fd, view)
            except BlockingIOError:
                return
            except OSError as exc:  # the writer died: nothing waits for it any more
                self._fail(exc)
                return
            self.out_bytes -= w
            if w < len(view):
                out[0] = (view[w:], n)
                continue
            out.popleft()
            self._out_items -= n
            self.sent += n

    # -- what the nodes call (the loop's thread) --------------------------------------------
    def log_frame(self, msg: Any, direction: str, verdict: str | None = None) -> None:
        self._q.append(("f", msg, direction, verdict))

    def log_tx(self, msg: Any) -> None:
        self._q.append(("f", msg, "tx", None))

    def log_event(self, kind: str, t_ns: int | None = None, *, level: int | str | None = None,
                  **fields: Any) -> None:
        self._q.append(("e", kind, time.time_ns() if t_ns is None else int(t_ns), fields, level))

    def log_record(self, topic: str, fields: Any, t_ns: int) -> None:
        self._q.append(("r", topic, fields, int(t_ns)))

    def declare_row(self, topic: str, names: Any, schema: Any) -> None:
        self._q.append(("d", topic, tuple(names), schema))

    def log_row(self, topic: str, values: Any, t_ns: int) -> None:
        self._q.append(("w", topic, values, t_ns))

    def attach(self, name: str, data: bytes, media_type: str) -> None:
        self._q.append(("a", name, bytes(data), media_type))

    def metadata(self, name: str, data: Any) -> None:
        self._q.append(("m", name, {str(k): str(v) for k, v in data.items()}))

    def throttle(self, high: int = 2_000, low: int = 500) -> float:
        """Block while more than ``high`` items wait, until ``low`` are left; returns the s
        waited. For loops without deadlines (lockstep), so the log keeps up with them.

        The pipe's back-pressure reaches the loop here. Small bounds keep each wait far below
        the peer's lockstep answer timeout (1,500 records at ~20-40 us is 30-60 ms)."""
        if self.backlog <= high or not self._pumping() or self.error is not None:
            return 0.0
        t0 = time.monotonic()
        while self.backlog > low and self._pumping() and self.error is None:
            time.sleep(0.002)
            self.pump()
        return time.monotonic() - t0

    def _pumping(self) -> bool:
        return not self._stop.is_set() if self._thread is None else self._thread.is_alive()

    @property
    def backlog(self) -> int:
        """Items not yet handed to the writer (queued or serialised)."""
        return len(self._q) + self._out_items

    def summary(self) -> dict[str, Any]:
        """Items handed over, the largest backlog (items, serialised bytes) and the error."""
        return {"sent": self.sent, "max_backlog_items": self.max_backlog,
                "max_backlog_bytes": self.max_out_bytes, "dropped": self.dropped,
                "error": None if self.error is None else str(self.error)}

    def close(self) -> None:
        """Hand everything over, wait for the writer to finish the file (idempotent).

        Raises
        ------
        McapWriterError
            If the writer failed: the file misses records (the writer said why on stderr).
        """
        if self._thread is None:
            if not self._stop.is_set():
                self._stop.set()
                self._finish()
        else:
            self._stop.set()
            if self._thread.is_alive():
                self._thread.join()
        with contextlib.suppress(OSError):
            self._pipe.close()
        rc = self._proc.wait()
        if self.error is None and self._out:
            self.error = RuntimeError(f"{self._out_items} records not handed over")
        if rc != 0 or self.error is not None:
            why = f"exit code {rc}" if rc != 0 else str(self.error)
            raise McapWriterError(f"MCAP writer for {self.path} failed ({why}): the log is "
                                  f"incomplete")


if __name__ == "__main__":  # the writer process (bridge.mcap_writer)
    from bridge.mcap_writer import writer_main

    sys.exit(writer_main())
