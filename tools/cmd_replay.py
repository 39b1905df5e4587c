"""``bench replay LOG``: send a log onto a bus with its original timing (see bridge.replay).

A damaged LOG (a killed node's MCAP, a cut file) is sent up to the damage; the command then says
where it stopped and why, and exits with code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from bridge.bus import add_bus_arguments, bus_from_args
from bridge.errors import BridgeError
from bridge.logs import LogReadReport, log_format
from bridge.replay import parse_ids, replay
from tools.checks import bus_reaches_peers, input_file, number
from tools.errors import BenchError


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
    p.set_defaults(func=run)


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
        )
    finally:
        bus.shutdown()
    s = stats.summary()
    line = f"sent {stats.sent} frames in {stats.duration_s:.3f} s"
    if stats.skipped:
        line += f", skipped {stats.skipped} error frames"
    if stats.failed:
        line += f", {stats.failed} sends failed"
    if not args.max_speed and stats.errors_s:
        line += (
            f"; timing error median {s['median_us']:.1f} us, p99 {s['p99_us']:.1f} us,"
            f" max {s['max_us']:.1f} us"
        )
    print(line)
    if not rep.complete:
        print(f"bench replay: error: {args.log} is damaged: read {rep.frames} frames, stopped at "
              f"{rep.unit} {rep.stopped_at}: {rep.error}; the frames before it were sent",
              file=sys.stderr)
        return 2
    return 1 if stats.failed else 0
