"""``bench decode LOG``: decode a CAN log through the DBC to a table, CSV or JSON lines."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cantools

from bridge.logs import iter_frames
from bridge.mcap_log import cantools_decoder

DEFAULT_DBC = Path(__file__).resolve().parents[1] / "dbc" / "suspension.dbc"


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("decode", help="decode a CAN log through the DBC")
    p.add_argument("log", help="log file (.mcap .log .asc .blf .trc .csv)")
    p.add_argument("--dbc", default=str(DEFAULT_DBC), help="DBC file (default dbc/suspension.dbc)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--csv", metavar="FILE", help="write long-format CSV: t,message,signal,value")
    out.add_argument("--json", action="store_true", help="print one JSON object a frame")
    p.set_defaults(func=run)


def decoded_rows(log: str, dbc: str) -> Iterator[tuple[float, str, dict[str, float], str]]:
    """``(timestamp [s], message name, signals, verdict)`` for every frame the DBC knows."""
    path = Path(dbc)
    if not path.is_file():
        raise FileNotFoundError(f"{dbc}: no such DBC file")
    try:
        db = cantools.database.load_file(str(path))
    except Exception as exc:  # cantools raises its own parse errors
        raise ValueError(f"{dbc}: not a readable DBC: {exc}") from exc
    decode = cantools_decoder(db)
    for msg in iter_frames(log):
        name, signals, verdict = decode(msg)
        if name is not None:
            yield msg.timestamp, name, signals, verdict


def run(args: argparse.Namespace) -> int:
    rows = decoded_rows(args.log, args.dbc)
    n = 0
    if args.csv:
        out = Path(args.csv)
        with out.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["timestamp", "message", "signal", "value"])
            for t, name, signals, _ in rows:
                for sig, val in signals.items():
                    w.writerow([repr(t), name, sig, repr(val)])
                n += 1
        print(f"{n} frames decoded -> {out}")
    elif args.json:
        for t, name, signals, verdict in rows:
            rec: dict[str, Any] = {"timestamp": t, "message": name, "signals": signals}
            if verdict:
                rec["verdict"] = verdict
            sys.stdout.write(json.dumps(rec) + "\n")
    else:
        for t, name, signals, verdict in rows:
            vals = " ".join(f"{k}={v:g}" for k, v in signals.items())
            print(f"{t:17.6f} {name} {vals}{' [' + verdict + ']' if verdict else ''}")
    return 0
