"""``bench convert IN OUT``: convert a CAN log between formats, keeping every frame.

Frames are read and written one at a time, so memory stays flat for any length of log. A
damaged line or record of IN is skipped and counted (``--strict``: the first ends the command
and nothing is written); damage no reader steps over (a cut file) ends the read there. Either
way the good frames are written, the command says where the damage was and exits with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from bridge.logs import STDIN, LogReadReport, iter_frames, log_format, open_writer, unsupported
from tools.checks import input_file, output_file
from tools.errors import BenchError

EXIT_DAMAGED = 2


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("convert", help="convert a CAN log between formats")
    p.add_argument("input", help="log to read (.mcap .log .asc .blf .trc .csv .mf4, text "
                   "formats also gzipped: .asc.gz ...; - for candump text on stdin)")
    p.add_argument("output", help="log to write; format from the extension")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument(
        "--drop-unsupported",
        action="store_true",
        help="drop frames OUT's format cannot hold (FD/remote/error) instead of refusing",
    )
    p.add_argument("--strict", action="store_true",
                   help="stop at the first damaged line or record of IN (default: skip and "
                   "count it)")
    p.set_defaults(func=run)


def part_name(dst: Path, fmt: str) -> Path:
    """The temporary file ``dst`` is written to: same folder and format (``x.part.asc.gz``)."""
    stem = dst.name[: len(dst.name) - len(fmt)] if dst.name.lower().endswith(fmt) else dst.name
    return dst.with_name(f"{stem}.part{dst.name[len(stem):]}")


def run(args: argparse.Namespace) -> int:
    src, dst = args.input, Path(args.output)
    log_format(src)
    fmt = log_format(dst, write=True)
    if src != STDIN:
        input_file(src, "input log")
    output_file(dst, "output log")
    if dst.exists() and not args.force:
        raise BenchError(f"{dst} exists; pass --force to overwrite it")
    if src != STDIN and Path(src).resolve() == dst.resolve():
        raise BenchError(f"{src}: input and output are the same file")
    # One pass, frame by frame (constant memory): a damaged input is converted around or up to
    # the damage and reported; frames OUT cannot hold are counted and, unless dropped, the
    # partial OUT is removed.
    rep = LogReadReport(str(src), fmt)
    lost: Counter[str] = Counter()
    n = 0
    tmp = part_name(dst, fmt)
    try:
        with open_writer(tmp, name=dst) as writer:
            for msg in iter_frames(src, tolerant=not args.strict, report=rep):
                kind = unsupported(fmt, msg)
                if kind is not None:
                    lost[kind] += 1
                    continue
                writer.on_message_received(msg)
                n += 1
        if lost and not args.drop_unsupported:
            kinds = ", ".join(f"{k} {what}" for what, k in sorted(lost.items()))
            raise BenchError(
                f"{fmt} cannot hold {kinds} frame(s) of {src}; choose another format or pass"
                " --drop-unsupported"
            )
        if not n and not lost and not rep.complete:
            raise ValueError(f"{rep}; nothing written")
        tmp.replace(dst)
    except ValueError as exc:
        if args.strict and not rep.complete:
            raise ValueError(f"{rep}; nothing written (--strict)") from None
        raise exc
    finally:
        tmp.unlink(missing_ok=True)
    note = f" (dropped {sum(lost.values())})" if lost else ""
    print(f"{src} -> {dst}: {n} frames{note}")
    if not rep.complete:
        print(f"bench convert: error: {src} is damaged: read {rep.frames} frames, "
              f"{rep.detail()}; the {n} good frames are in {dst}", file=sys.stderr)
        return EXIT_DAMAGED
    return 0

