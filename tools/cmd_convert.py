"""``bench convert IN OUT``: convert a CAN log between formats, keeping every frame.

A damaged IN (cut short, corrupted) is converted up to the damage; the command then says where
it stopped and why, and exits with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from bridge.logs import LogReadReport, iter_frames, log_format, unsupported, write_frames
from tools.checks import input_file, output_file
from tools.errors import BenchError

EXIT_DAMAGED = 2


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("convert", help="convert a CAN log between formats")
    p.add_argument("input", help="log to read (.mcap .log .asc .blf .trc .csv)")
    p.add_argument("output", help="log to write; format from the extension")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument(
        "--drop-unsupported",
        action="store_true",
        help="drop frames OUT's format cannot hold (FD/remote/error) instead of refusing",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    src, dst = Path(args.input), Path(args.output)
    log_format(src)
    fmt = log_format(dst, write=True)
    input_file(src, "input log")
    output_file(dst, "output log")
    if dst.exists() and not args.force:
        raise BenchError(f"{dst} exists; pass --force to overwrite it")
    if src.resolve() == dst.resolve():
        raise BenchError(f"{src}: input and output are the same file")
    # A damaged input: the frames before the damage are converted, the damage is reported.
    rep = LogReadReport(str(src), src.suffix.lower())
    frames = list(iter_frames(src, tolerant=True, report=rep))
    if not frames and not rep.complete:
        raise ValueError(f"{rep}; nothing written")
    lost = Counter(k for k in (unsupported(fmt, m) for m in frames) if k is not None)
    if lost and not args.drop_unsupported:
        kinds = ", ".join(f"{n} {k}" for k, n in sorted(lost.items()))
        raise BenchError(
            f"{fmt} cannot hold {kinds} frame(s) of {src}; choose another format or pass"
            " --drop-unsupported"
        )
    keep = [m for m in frames if unsupported(fmt, m) is None]
    tmp = dst.with_name(dst.name + ".part" + dst.suffix)
    try:
        n = write_frames(tmp, keep)
        tmp.replace(dst)
    finally:
        tmp.unlink(missing_ok=True)
    note = f" (dropped {sum(lost.values())})" if lost else ""
    print(f"{src} -> {dst}: {n} frames{note}")
    if not rep.complete:
        print(f"bench convert: error: {src} is damaged: read {rep.frames} frames, stopped at "
              f"{rep.unit} {rep.stopped_at}: {rep.error}; the {n} good frames are in {dst}",
              file=sys.stderr)
        return EXIT_DAMAGED
    return 0
