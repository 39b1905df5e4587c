"""The MCAP writer process of :class:`bridge.mcap_proc.ProcessLog` (``python -m
bridge.mcap_proc --fd N``): reads the node's length-prefixed pickled batches from stdin and
writes them, in order, with :class:`bridge.mcap_log.McapLogger` into the file descriptor ``N``.

Runs of frames are encoded here and logged together (half the writer's CPU a frame), each with
its decoded signals when ``--decoded``. The logger writes chunks in this process's main thread
while records flow, its flush thread only when the node is quiet. The process stays
SCHED_OTHER, with nice -5 where allowed: it wins CPU from ordinary jobs but never from the
real-time loops. Disk full or a vanished file: one line on stderr, exit 1 (the node sees its
pipe break). glibc's heap is trimmed every 10 s (:mod:`bridge.heaptrim`).

Written by hand: the other end of the pipe protocol of :mod:`bridge.mcap_proc`.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import signal
import sys
import threading
from typing import IO, Any, cast

from bridge.heaptrim import HeapTrimmer
from bridge.mcap_decode import FrameDecoder
from bridge.mcap_proc import _LEN, FrameView
from bridge.mcap_records import frame_json


def _read_exact(f: IO[bytes], n: int) -> bytes | None:
    data = f.read(n)
    return data if len(data) == n else None


def _apply(logger: Any, op: tuple[Any, ...]) -> None:
    kind = op[0]
    if kind == "f":
        logger.log_frame(FrameView(*op[1:12]), op[12], op[13])
    elif kind == "w":
        logger.log_row(op[1], op[2], op[3])
    elif kind == "e":
        logger.log_event(op[1], op[2], level=op[4] if len(op) > 4 else None, **op[3])
    elif kind == "r":
        logger.log_record(op[1], op[2], op[3])
    elif kind == "d":
        logger.declare_row(op[1], op[2], op[3])
    elif kind == "a":
        logger.attach(op[1], op[2], op[3])
    elif kind == "m":
        logger.metadata(op[1], op[2])
    else:
        raise ValueError(f"log item {kind!r}: expected one of f, w, e, r, d, a, m")


def _apply_batch(logger: Any, ops: list[tuple[Any, ...]], *, fast: bool,
                 decoder: FrameDecoder | None = None) -> list[Exception]:
    """Apply one batch in order; the errors of the items not written. With ``fast`` runs of
    frames are encoded here and logged together (half the writer's CPU a frame:
    docs/bridge-logging.md), each with its decoded signals when there is a ``decoder``."""
    errors: list[Exception] = []
    run: list[Any] = []
    flush = logger.log_frame_records if decoder is None else logger.log_decoded_frame_records
    for op in ops:
        try:
            if fast and op[0] == "f":
                rec: tuple[Any, ...] = frame_json(*op[1:14])
                if decoder is not None:
                    got = decoder.decode(op[2], op[3], op[7], op[8], op[10], op[13])
                    rec = (*rec, None, None) if got is None else (*rec, *got)
                run.append(rec)
                continue
            if run:
                flush(run)
                run = []
            _apply(logger, op)
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            errors.append(exc)
    if run:
        flush(run)
    return errors


def writer_main(argv: list[str] | None = None) -> int:
    """``python -m bridge.mcap_proc --fd N``: write the batches on stdin into MCAP file ``N``."""
    p = argparse.ArgumentParser(prog="python -m bridge.mcap_proc")
    p.add_argument("--fd", type=int, required=True)
    p.add_argument("--flush", type=float, default=1.0)
    p.add_argument("--chunk-size", type=int, default=8 << 20)
    p.add_argument("--name", default="")
    p.add_argument("--decoded", action="store_true")
    p.add_argument("--node", default="")
    p.add_argument("--foxglove", type=int, default=None, metavar="PORT")
    args = p.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the node decides when the log ends
    with contextlib.suppress(OSError):  # root / CAP_SYS_NICE only: ahead of ordinary jobs
        os.setpriority(os.PRIO_PROCESS, 0, -5)
    db = decoder = None
    if args.decoded:
        from bridge.dbc import load_database
        db = load_database()
        decoder = FrameDecoder(db)

    def give_up(exc: BaseException) -> None:  # disk full, file gone: one line, no traceback
        print(f"mcap writer {args.name}: cannot write the file: {exc}", file=sys.stderr,
              flush=True)
        os._exit(1)  # the node sees its pipe break; finishing the file would fail the same way

    threading.excepthook = lambda hook: give_up(hook.exc_value or RuntimeError("thread died"))
    try:
        return _write_batches(args, db, decoder)
    except OSError as exc:
        give_up(exc)
        return 1


def _write_batches(args: argparse.Namespace, db: Any, decoder: Any) -> int:
    """The writer's loop: batches from stdin into the MCAP file ``args.fd``."""
    from bridge.mcap_log import McapLogger

    live = None
    if args.foxglove is not None:
        from bridge.foxglove_live import LiveServer
        try:
            live = LiveServer(args.foxglove, name=args.node or args.name)
            print(f"{args.node or 'mcap writer'}: Foxglove live view on "
                  f"ws://127.0.0.1:{live.port}", file=sys.stderr, flush=True)
        except (ImportError, OSError, RuntimeError) as err:  # no SDK, port taken: log anyway
            print(f"mcap writer {args.name}: no live view on port {args.foxglove}: {err}",
                  file=sys.stderr, flush=True)
    src = sys.stdin.buffer
    errors = 0
    trimmer = HeapTrimmer()  # RSS follows what is in use (bridge/heaptrim.py)
    # blocking reads; the logger writes chunks in this thread while records flow, its flush
    # thread only when the node is quiet (see the module docstring)
    with os.fdopen(args.fd, "wb") as f, McapLogger(f, db=db, flush_interval=args.flush,
                                                   chunk_size=args.chunk_size, node=args.node,
                                                   live=live) as log:
        while (head := _read_exact(src, _LEN.size)) is not None:
            body = _read_exact(src, _LEN.unpack(head)[0])
            if body is None:
                print(f"mcap writer {args.name}: input cut inside a batch", file=sys.stderr)
                return 1
            for exc in _apply_batch(log, cast(list[tuple[Any, ...]], pickle.loads(body)),
                                    fast=True, decoder=decoder):
                errors += 1
                if errors == 1:
                    print(f"mcap writer {args.name}: record not written: {exc}",
                          file=sys.stderr)
            trimmer.poll()
    if live is not None:
        live.close()
    return 1 if errors else 0
