"""``bench decode LOG``: decode a CAN log through the DBC to a table, CSV or JSON lines.

A damaged LOG is decoded up to the damage; the command then says where it stopped and why, and
exits with code 2. A bad DBC, LOG or ``--csv`` path fails before anything is written.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cantools

from bridge.logs import LogReadReport, iter_frames, log_format
from bridge.mcap_log import cantools_decoder
from tools.checks import input_file, output_file

DEFAULT_DBC = Path(__file__).resolve().parents[1] / "dbc" / "suspension.dbc"


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("decode", help="decode a CAN log through the DBC")
    p.add_argument("log", help="log file (.mcap .log .asc .blf .trc .csv)")
    p.add_argument("--dbc", default=str(DEFAULT_DBC), help="DBC file (default dbc/suspension.dbc)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--csv", metavar="FILE", help="write long-format CSV: t,message,signal,value")
    out.add_argument("--json", action="store_true", help="print one JSON object a frame")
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


def decoded_rows(log: str, dbc: str, report: LogReadReport | None = None,
                 ) -> Iterator[tuple[float, str, dict[str, float], str]]:
    """``(timestamp [s], message name, signals, verdict)`` for every frame the DBC knows.

    The DBC and the log are checked before the first row; with ``report`` a damaged log yields
    the rows before the damage and ``report`` says where it stopped (else ``ValueError``).
    """
    decode = cantools_decoder(load_dbc(dbc))
    input_file(log, "log")
    frames = iter_frames(log, tolerant=report is not None, report=report)
    return ((msg.timestamp, name, signals, verdict) for msg in frames
            for name, signals, verdict in (decode(msg),) if name is not None)


def run(args: argparse.Namespace) -> int:
    log_format(args.log)
    out = output_file(args.csv, "--csv") if args.csv else None
    rep = LogReadReport(args.log, Path(args.log).suffix.lower())
    rows = decoded_rows(args.log, args.dbc, rep)
    n = 0
    if out is not None:
        tmp = out.with_name(out.name + ".part")
        try:  # into OUT.part, renamed at the end: a failing decode leaves an existing OUT alone
            with tmp.open("w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["timestamp", "message", "signal", "value"])
                for t, name, signals, _ in rows:
                    for sig, val in signals.items():
                        w.writerow([repr(t), name, sig, repr(val)])
                    n += 1
            if rep.frames and not n:
                raise ValueError(_no_match(rep.frames, args))
            tmp.replace(out)
        finally:
            tmp.unlink(missing_ok=True)
        print(f"{n} frames decoded -> {out}")
    elif args.json:
        for t, name, signals, verdict in rows:
            rec: dict[str, Any] = {"timestamp": t, "message": name, "signals": signals}
            if verdict:
                rec["verdict"] = verdict
            sys.stdout.write(json.dumps(rec) + "\n")
            n += 1
    else:
        for t, name, signals, verdict in rows:
            vals = " ".join(f"{k}={v:g}" for k, v in signals.items())
            print(f"{t:17.6f} {name} {vals}{' [' + verdict + ']' if verdict else ''}")
            n += 1
    if rep.frames and not n:
        raise ValueError(_no_match(rep.frames, args))
    if not rep.complete:
        sys.stdout.flush()
        print(f"bench decode: error: {args.log} is damaged: read {rep.frames} frames, stopped "
              f"at {rep.unit} {rep.stopped_at}: {rep.error}; the {n} decoded frames before it "
              "are kept", file=sys.stderr)
        return 2
    return 0


def _no_match(frames: int, args: argparse.Namespace) -> str:
    return (f"none of the {frames} frames of {args.log} is a message of --dbc {args.dbc!r}: "
            "expected the DBC the log was recorded with")
