"""``bench decode LOG``: decode a CAN log through the DBC, as ``cantools decode`` does.

LOG is any log the bench reads, or ``-`` for candump output on standard input (every candump
layout: ``-l``, the screen with ``-ta -tA -td -tz``, ``-x``, ``-a``, CAN FD). Each frame is one
row: its signals (choice names unless ``--no-choices``; shortest round-trip floats) and, for
the bench's own frames, the E2E verdict; or, for a frame the DBC cannot decode, why (unknown
frame id, wrong data size, error or remote frame). Rows go to the terminal, to a long-format
CSV or as JSON lines, frame by frame (memory stays flat).

A ``--dbc`` that lacks a message of the bench's DBC present in LOG is refused (one line, exit
2): its frames would all go undecoded. A damaged line or record of LOG is skipped and counted
(``--strict``: the first ends the command); the command then says where and exits with code 2.
A bad DBC, LOG or ``--csv`` path fails before anything is written.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import cantools

from bridge.codec import Codec
from bridge.dbc import DEFAULT_DBC
from bridge.log_decode import LogDecoder, Row
from bridge.logs import STDIN, LogReadReport, iter_frames, log_format
from tools.checks import input_file, output_file
from tools.errors import BenchError

CSV_HEADER = ("timestamp", "message", "signal", "value", "e2e")
#: Frames read before the first row, to check that ``--dbc`` has the bench's messages in LOG.
LOOKAHEAD = 5000


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "decode", help="decode a CAN log through the DBC (as cantools decode)",
        description="Decode a CAN log through the DBC: one row a frame, with its signals, "
        "its E2E verdict (the bench's frames) or why it is not decoded.")
    p.add_argument("log", help="log file (.mcap .log .asc .blf .trc .csv .mf4, text formats "
                   "also .gz), or - for candump output on stdin (any candump layout)")
    p.add_argument("--dbc", default=str(DEFAULT_DBC), help="DBC file (default dbc/suspension.dbc)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--csv", metavar="FILE",
                     help=f"write long-format CSV, header {','.join(CSV_HEADER)} (decoded "
                     "frames only; the others are counted)")
    out.add_argument("--json", action="store_true",
                     help="print one JSON object a frame: timestamp, channel, id, message, "
                     "signals, e2e, or error")
    p.add_argument("--no-choices", action="store_true",
                   help="print choice signals as numbers, not by their names")
    p.add_argument("--strict", action="store_true",
                   help="stop at the first damaged line or record (default: skip, count it)")
    p.set_defaults(func=run)


def load_dbc(dbc: str) -> Any:
    """The cantools database of ``dbc``; one-line errors for a missing or unreadable file."""
    path = input_file(dbc, "--dbc")
    try:
        db = cantools.database.load_file(str(path))
    except Exception as exc:  # cantools raises its own parse errors
        raise ValueError(f"--dbc {dbc!r}: not a readable DBC: {str(exc).strip()}") from None
    if not isinstance(db, cantools.database.can.Database) or not db.messages:
        raise ValueError(f"--dbc {dbc!r}: no CAN messages in it: expected a DBC with BO_ lines")
    return db


class _Needed:
    """The bench's messages (``dbc/suspension.dbc``) that the chosen DBC lacks, as met.

    A frame counts as the bench's when it passes the bench's E2E check (length, CRC with the
    message's data ID, alive counter): another system's frame that merely shares an id does
    not make the DBC lack anything.
    """

    def __init__(self, decoder: LogDecoder, dbc: str) -> None:
        self.missing: Counter[str] = Counter()
        self._bench: dict[int, tuple[str, Codec]] = {}
        if Path(dbc).resolve() != DEFAULT_DBC.resolve():
            for fd in (False, True):
                codec = Codec(fd=fd)
                for name in codec.specs:
                    frame_id = codec.frame_id(name)
                    if not decoder.knows(frame_id):
                        self._bench[frame_id] = (name, codec)

    @property
    def active(self) -> bool:
        """Whether there is anything to check (a DBC other than the bench's)."""
        return bool(self._bench)

    def note(self, msg: can.Message) -> None:
        if self._bench and not msg.is_error_frame:
            hit = self._bench.get(msg.arbitration_id)
            if hit is not None and hit[1].decode(msg).valid:
                self.missing[hit[0]] += 1

    def lacking(self) -> bool:
        """Whether a bench message the DBC lacks came at least twice with its E2E right."""
        return any(k >= 2 for k in self.missing.values())

    def error(self, log: str, dbc: str) -> str:
        names = ", ".join(f"{n} ({k} frames)" for n, k in self.missing.most_common(3))
        more = len(self.missing) - 3
        return (f"--dbc {dbc!r} has no message {names}{f' and {more} more' if more > 0 else ''}"
                f" of the bench frames in {log}: expected the DBC the log was recorded with "
                "(default dbc/suspension.dbc)")


def decoded_rows(log: str, dbc: str, report: LogReadReport, *, choices: bool = True,
                 strict: bool = False) -> Iterator[Row]:
    """One :class:`Row` for every frame of ``log``, decoded through ``dbc``.

    The DBC, the log and (in the first :data:`LOOKAHEAD` frames of a file) that the DBC has
    the bench's messages the log holds are checked before the first row; past them, and on
    stdin, the first bench message found missing ends the rows with the error.

    Raises
    ------
    ValueError, BenchError
        Unreadable DBC or log; a DBC lacking bench messages of the log.
    """
    db = load_dbc(dbc)
    decoder = LogDecoder(db, dbc, decode_choices=choices)
    if log != STDIN:
        input_file(log, "log")
    frames = iter_frames(log, tolerant=not strict, report=report)
    needed = _Needed(decoder, dbc)
    head: list[can.Message] = []
    if needed.active and log != STDIN:  # a live stream (stdin) is checked as it flows
        head = list(itertools.islice(frames, LOOKAHEAD))
        for msg in head:
            needed.note(msg)
        if needed.lacking():
            raise BenchError(needed.error(log, dbc))
    return _rows(itertools.chain(head, frames), len(head), decoder, needed, log, dbc)


def _rows(frames: Iterator[can.Message], checked: int, decoder: LogDecoder, needed: _Needed,
          log: str, dbc: str) -> Iterator[Row]:
    for k, msg in enumerate(frames):
        if needed.active and k >= checked:
            needed.note(msg)
            if needed.lacking():  # met past the look-ahead: stop at once, in one line
                raise BenchError(needed.error(log, dbc))
        yield decoder.decode(msg)


def _value(v: float | int | str) -> str:
    return v if isinstance(v, str) else repr(v)


def _table_line(row: Row, units: dict[tuple[str, str], str]) -> str:
    head = f"{row.timestamp:17.6f}  {row.channel if row.channel is not None else '-'}  " \
           f"{row.id_text:>8}"
    if row.problem is not None:
        return f"{head}  {row.name + ': ' if row.name else ''}{row.problem}"
    sigs = ", ".join(
        f"{k}: {_value(v)}" + (f" {units[(row.name or '', k)]}"
                               if not isinstance(v, str) and units.get((row.name or '', k))
                               else "")
        for k, v in row.signals.items())
    return f"{head}  {row.name}({sigs}){'  e2e=' + row.e2e if row.e2e else ''}"


def _json_line(row: Row) -> str:
    rec: dict[str, Any] = {"timestamp": row.timestamp, "channel": row.channel,
                           "id": f"0x{row.id_text}", "message": row.name}
    if row.problem is None:
        rec["signals"] = row.signals
        if row.e2e:
            rec["e2e"] = row.e2e
    else:
        rec["error"] = row.problem
    return json.dumps(rec)


def run(args: argparse.Namespace) -> int:
    log_format(args.log)
    out = output_file(args.csv, "--csv") if args.csv else None
    rep = LogReadReport(args.log, log_format(args.log))
    rows = decoded_rows(args.log, args.dbc, rep, choices=not args.no_choices,
                        strict=args.strict)
    n = known = 0  # frames decoded; frames of a message of the DBC
    problems: Counter[str] = Counter()
    if out is not None:
        tmp = out.with_name(out.name + ".part")
        try:  # into OUT.part, renamed at the end: a failing decode leaves an existing OUT alone
            with tmp.open("w", newline="") as f:
                w = csv.writer(f)
                w.writerow(CSV_HEADER)
                for row in rows:
                    known += row.name is not None
                    if row.problem is not None:
                        problems[row.kind] += 1
                        continue
                    for sig, val in row.signals.items():
                        w.writerow([repr(row.timestamp), row.name, sig, _value(val), row.e2e])
                    n += 1
            if rep.frames and not known:
                raise ValueError(_no_match(rep.frames, args))
            tmp.replace(out)
        finally:
            tmp.unlink(missing_ok=True)
        extra = "".join(f", {k} {what}" for what, k in sorted(problems.items()))
        print(f"{n} frames decoded{extra} -> {out}")
    else:
        db = load_dbc(args.dbc)
        units = {(m.name, s.name): s.unit for m in db.messages for s in m.signals if s.unit}
        try:
            for row in rows:
                line = _json_line(row) if args.json else _table_line(row, units)
                sys.stdout.write(line + "\n")
                known += row.name is not None
        except BrokenPipeError:  # `bench decode x.mcap | head`: the reader has seen enough
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
    if rep.frames and not known:
        raise ValueError(_no_match(rep.frames, args))
    if not rep.complete:
        sys.stdout.flush()
        print(f"bench decode: error: {args.log} is damaged: read {rep.frames} frames, "
              f"{rep.detail()}; the frames around the damage are decoded", file=sys.stderr)
        return 2
    return 0


def _no_match(frames: int, args: argparse.Namespace) -> str:
    return (f"none of the {frames} frames of {args.log} is a message of --dbc {args.dbc!r}: "
            "expected the DBC the log was recorded with")
