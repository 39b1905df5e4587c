"""``bench replay LOG``: send a log onto a bus with its original timing (see bridge.replay).

While it runs, a progress line (frames and log time sent) is drawn on stderr: a rich bar on a
terminal, a plain line every 5 s otherwise (``--no-progress``: none). Ctrl-C stops the replay and
still prints the summary (exit code 130). A damaged LOG (a killed node's MCAP, a cut file) is
sent up to the damage; the command then says where it stopped and why, and exits with code 2.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from bridge.bus_args import add_bus_arguments, bus_from_args
from bridge.errors import BridgeError
from bridge.logs import LogReadReport, log_format
from bridge.replay import ReplayProgress, ReplayStats, parse_ids, replay
from tools.checks import bus_reaches_peers, input_file, number
from tools.errors import BenchError
from tools.runfiles import bus_description

EXIT_INTERRUPTED = 130


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("replay", help="send a CAN log onto a bus with its original timing")
    p.add_argument("log", help="log file (.mcap .log .asc .blf .trc .csv)")
    add_bus_arguments(p)
    p.add_argument("--speed", type=float, default=1.0, help="time scale (2 = twice as fast)")
    p.add_argument("--loop", action="store_true", help="repeat until interrupted")
    p.add_argument("--ids", default=None, help="only these ids, e.g. 0x100,0x101")
    p.add_argument("--max-speed", action="store_true", help="send back to back, no timing")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace under SCHED_FIFO (needs root/CAP_SYS_NICE; ignored where refused)",
    )
    p.add_argument("--no-progress", action="store_true",
                   help="no progress line on stderr while sending")
    p.set_defaults(func=run)


class ProgressView:
    """Draws a :class:`ReplayProgress` on stderr from a daemon thread until :meth:`stop`.

    On a terminal: a rich bar redrawn twice a second (transient). Elsewhere (a log file, a
    pipe): one plain line every ``every_s`` seconds. Drawing takes the GIL for about a
    millisecond, so it is kept rare beside the pacing loop.
    """

    def __init__(self, progress: ReplayProgress, console: Console, every_s: float = 5.0) -> None:
        self.p, self.console, self.every_s = progress, console, every_s
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay-progress", daemon=True)

    def start(self) -> ProgressView:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._done.set()
        self._thread.join(timeout=2.0)

    def _text(self) -> str:
        p = self.p
        of = "" if p.total is None else f" of {p.total}"
        return f"sent {p.sent}{of} frames, {p.offset_s:.1f} of {p.span_s:.1f} s of log"

    def _run(self) -> None:
        if not self.console.is_terminal:
            while not self._done.wait(self.every_s):
                print(f"bench replay: {self._text()}", file=sys.stderr, flush=True)
            return
        columns = (TextColumn("replay"), BarColumn(), TextColumn("{task.description}"),
                   TimeElapsedColumn())
        with Progress(*columns, console=self.console, transient=True,
                      auto_refresh=False) as bar:
            task = bar.add_task(self._text(), total=self.p.total)
            while not self._done.wait(0.5):
                bar.update(task, completed=self.p.sent, total=self.p.total,
                           description=self._text())
                bar.refresh()


def summary_line(stats: ReplayStats, total: int | None, max_speed: bool) -> str:
    """``sent N frames in S s[, skipped...][; timing error ...]`` (and how far a stop got)."""
    line = f"sent {stats.sent} frames in {stats.duration_s:.3f} s"
    if stats.interrupted:
        of = "" if total is None else f" of {total}"
        line = f"interrupted: sent {stats.sent}{of} frames in {stats.duration_s:.3f} s"
    if stats.skipped:
        line += f", skipped {stats.skipped} error frames"
    if stats.failed:
        line += f", {stats.failed} sends failed"
    if not max_speed and stats.errors_s:
        line += (
            f"; timing error median {stats.median_us:.1f} us, p99 {stats.p99_us:.1f} us,"
            f" max {stats.max_us:.1f} us"
        )
    return line


def run(args: argparse.Namespace) -> int:
    ids = parse_ids(args.ids)
    number(args.speed, "--speed", lo=0.0)
    log_format(args.log)
    input_file(args.log, "log")
    bus_reaches_peers(args)
    rep = LogReadReport(args.log, Path(args.log).suffix.lower())
    try:
        bus = bus_from_args(args)
    except BridgeError as exc:
        raise BenchError(str(exc)) from None
    progress = ReplayProgress()
    print(f"replaying {args.log} onto {bus_description(bus)}", flush=True)
    view = None if args.no_progress else ProgressView(progress, Console(stderr=True)).start()
    t0 = time.monotonic()
    try:
        stats = replay(
            args.log,
            bus,
            speed=args.speed,
            repeat=0 if args.loop else 1,
            ids=ids,
            max_speed=args.max_speed,
            rt=args.realtime,
            report=rep,
            progress=progress,
        )
    except KeyboardInterrupt:  # while the log was being read: nothing sent
        stats = ReplayStats(interrupted=True, duration_s=time.monotonic() - t0)
    finally:
        if view is not None:
            view.stop()
        bus.shutdown()
    print(summary_line(stats, progress.total, args.max_speed), flush=True)
    if stats.interrupted:
        return EXIT_INTERRUPTED
    if not rep.complete:
        print(f"bench replay: error: {args.log} is damaged: read {rep.frames} frames, stopped at "
              f"{rep.unit} {rep.stopped_at}: {rep.error}; the frames before it were sent",
              file=sys.stderr)
        return 2
    return 1 if stats.failed else 0
