"""The bench's CSV log: python-can's seven columns, then direction, FD flags and channel.

python-can's :class:`can.io.csv.CSVWriter` writes ``timestamp,arbitration_id,extended,remote,
error,dlc,data`` (data in base64) and drops the direction, the FD flags and the channel. The
bench writes the same seven columns, unchanged, followed by ``direction`` (``rx``/``tx``),
``fd``, ``brs``, ``esi`` (``1``/``0``) and ``channel`` (empty for none), so a spreadsheet or
pandas reads it as before and nothing of the frame is lost. python-can's own ``CSVReader``
splits a line into exactly seven fields, so it cannot read these files; this reader reads both
layouts (python-can's exactly as python-can reads it). Hand-written: python-can's CSV classes
have no hook for extra columns.
"""

from __future__ import annotations

import csv
from base64 import b64decode, b64encode
from collections.abc import Iterator
from typing import Any

import can
from can.io.generic import TextIOMessageWriter

PYTHON_CAN_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"
EXTRA_COLUMNS = "direction,fd,brs,esi,channel"
HEADER = f"{PYTHON_CAN_HEADER},{EXTRA_COLUMNS}"


class BenchCSVWriter(TextIOMessageWriter):
    """python-can writer of the bench's CSV layout (see the module docstring)."""

    def __init__(self, file: Any, **kwargs: Any) -> None:
        if kwargs.get("append"):
            raise ValueError("BenchCSVWriter cannot append: choose a new file")
        super().__init__(file, mode="w")
        self._csv = csv.writer(self.file, lineterminator="\n")
        self.file.write(HEADER + "\n")

    def on_message_received(self, msg: can.Message) -> None:
        ch = msg.channel
        self._csv.writerow((
            repr(msg.timestamp), hex(msg.arbitration_id), int(bool(msg.is_extended_id)),
            int(bool(msg.is_remote_frame)), int(bool(msg.is_error_frame)), msg.dlc,
            b64encode(bytes(msg.data)).decode("ascii"), "rx" if msg.is_rx else "tx",
            int(bool(msg.is_fd)), int(bool(msg.bitrate_switch)),
            int(bool(msg.error_state_indicator)), "" if ch is None else ch,
        ))


def _channel(text: str) -> int | str | None:
    if text == "":
        return None
    return int(text) if text.isdigit() else text


def parse_csv_row(fields: list[str], extended: bool) -> can.Message:
    """One data row of either layout as a :class:`can.Message`; ``ValueError`` if damaged."""
    want = 12 if extended else 7
    if len(fields) != want:
        raise ValueError(f"{len(fields)} fields: expected {want}")
    timestamp, ident, ext, remote, error, dlc, data = fields[:7]
    kw: dict[str, Any] = {}
    if extended:
        direction, fd, brs, esi, ch = fields[7:]
        if direction not in ("rx", "tx") or {fd, brs, esi} - {"0", "1"}:
            raise ValueError(f"direction {direction!r} or flags {fd},{brs},{esi}: expected "
                             "rx/tx and 0/1")
        kw = {"is_rx": direction == "rx", "is_fd": fd == "1", "bitrate_switch": brs == "1",
              "error_state_indicator": esi == "1", "channel": _channel(ch)}
    return can.Message(timestamp=float(timestamp), is_remote_frame=remote == "1",
                       is_extended_id=ext == "1", is_error_frame=error == "1",
                       arbitration_id=int(ident, 16), dlc=int(dlc), data=b64decode(data), **kw)


def iter_csv(lines: Iterator[str], on_damage: Any, line_no: Any) -> Iterator[can.Message]:
    """Frames of a CSV log of either layout; a damaged row goes to ``on_damage(line, why)``.

    ``lines`` yields the text lines (the first is the header, skipped as python-can does);
    ``line_no()`` is the 1-based number of the last line taken.
    """
    try:
        header = next(lines)
    except StopIteration:
        return
    extended = header.strip() == HEADER
    rows = csv.reader(lines) if extended else (ln.rstrip("\r\n").split(",") for ln in lines)
    while True:
        try:
            fields = next(rows)
        except StopIteration:
            return
        except csv.Error as exc:
            on_damage(line_no(), f"not a valid .csv line (csv.Error: {exc})")
            continue
        if not fields or fields == [""]:
            continue
        try:
            msg = parse_csv_row(fields, extended)
        except (ValueError, TypeError) as exc:
            on_damage(line_no(), f"not a valid .csv frame line ({type(exc).__name__}: {exc})")
            continue
        yield msg
