"""``bench convert IN OUT``: convert a CAN log between formats, keeping every frame."""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
from typing import Any

from bridge.logs import iter_frames, log_format, unsupported, write_frames
from tools.errors import BenchError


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
    if dst.exists() and not args.force:
        raise BenchError(f"{dst} exists; pass --force to overwrite it")
    if src.resolve() == dst.resolve():
        raise BenchError(f"{src}: input and output are the same file")
    frames = list(iter_frames(src))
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
    return 0
