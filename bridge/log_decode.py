"""Decode logged frames through a DBC the way ``cantools decode`` does, one row a frame.

Every frame gives a :class:`Row`: decoded signals, or why not (an unknown frame id, a data
length other than the DBC's, an error or remote frame), never a silent skip. As in
``cantools decode``, lengths are checked strictly (a 10-byte frame is not decoded as a 1-byte
message) and choices are shown by name unless ``decode_choices=False``. Physical values are
``raw * scale + offset`` computed in decimal and rounded once to the nearest float, so a value
the DBC can represent prints as its shortest decimal (``0.00164``, not
``0.0016400000000000002``). Frames of the bench's own messages also carry their E2E verdict
(:class:`bridge.codec.Codec`, the CRC and alive counter); the arithmetic of the values is
hand-written (cantools scales in binary floating point).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

import can
from cantools.database.errors import DecodeError

from bridge.codec import Codec

_EXTENDED = 0x8000_0000


@dataclass
class Row:
    """One frame through the DBC.

    ``signals`` holds physical values (SI units of the DBC) or choice names; ``problem`` is
    ``None`` for a decoded frame, else why it is not decoded (then ``signals`` is empty).
    """

    timestamp: float
    channel: Any
    frame_id: int
    extended: bool
    name: str | None
    signals: dict[str, float | int | str] = field(default_factory=dict)
    e2e: str = ""
    problem: str | None = None
    kind: str = ""  # the problem's kind: "unknown id", "wrong length", "error frame", ...

    @property
    def id_text(self) -> str:
        """The id as candump prints it (3 or 8 hex digits)."""
        return f"{self.frame_id:08X}" if self.extended else f"{self.frame_id:03X}"


def key_of(frame_id: int, extended: bool) -> int:
    """A lookup key that tells an 11-bit id from the same 29-bit one."""
    return frame_id | (_EXTENDED if extended else 0)


def _physical(sig: Any, raw: Any) -> float | int:
    if sig.is_float or isinstance(raw, float):
        return raw * sig.scale + sig.offset
    scale, offset = sig.scale, sig.offset
    if isinstance(scale, int) and isinstance(offset, int):
        return raw * scale + offset
    return float(Decimal(raw) * Decimal(repr(scale)) + Decimal(repr(offset)))


class LogDecoder:
    """Decode frames through the cantools database ``db``.

    Parameters
    ----------
    db
        A cantools CAN ``Database``.
    dbc_path
        Its file, for the E2E check (messages with the bench's CRC/Counter layout).
    decode_choices
        Show a signal's choice name where its raw value has one.
    """

    def __init__(self, db: Any, dbc_path: str | None, *, decode_choices: bool = True) -> None:
        self.db = db
        self.decode_choices = decode_choices
        # by frame id alone, as cantools looks messages up (a DBC holds an id once)
        self._by_id = {m.frame_id: m for m in db.messages}
        self._codecs: list[Codec] = []
        for fd in (False, True):
            # not a DBC of the bench's layout: no E2E verdicts
            with contextlib.suppress(ValueError, KeyError, TypeError):
                self._codecs.append(Codec(dbc_path, fd=fd))  # type: ignore[arg-type]
        self._e2e_keys = {key_of(c.frame_id(n), c.spec(n).is_extended_id): c
                          for c in self._codecs for n in c.specs}

    def knows(self, frame_id: int) -> bool:
        """Whether the DBC has a message of this id."""
        return frame_id in self._by_id

    def decode(self, msg: can.Message) -> Row:
        """The :class:`Row` of ``msg``; never raises."""
        row = Row(msg.timestamp, msg.channel, msg.arbitration_id, msg.is_extended_id, None)
        if msg.is_error_frame:
            row.problem = row.kind = "error frame"
            return row
        message = self._by_id.get(msg.arbitration_id)
        if message is None:
            row.problem = (f"Unknown frame id {msg.arbitration_id} "
                           f"(0x{msg.arbitration_id:x})")
            row.kind = "unknown id"
            return row
        row.name = message.name
        if msg.is_remote_frame:
            row.problem = f"remote frame (dlc {msg.dlc}): no data to decode"
            row.kind = "remote frame"
            return row
        data = bytes(msg.data)
        if len(data) != message.length:
            row.problem = f"Wrong data size: {len(data)} instead of {message.length} bytes"
            row.kind = "wrong length"
            return row
        try:
            raw = message.decode(data, decode_choices=False, scaling=False,
                                 allow_truncated=False, allow_excess=False)
        except (DecodeError, ValueError, KeyError, IndexError) as exc:
            row.problem = f"not decodable: {exc}"
            row.kind = "undecodable"
            return row
        sigs = {s.name: s for s in message.signals}
        for name, value in raw.items():
            sig = sigs[name]
            choice = sig.choices.get(value) if (self.decode_choices and sig.choices) else None
            row.signals[name] = str(choice) if choice is not None else _physical(sig, value)
        codec = self._e2e_keys.get(key_of(msg.arbitration_id, msg.is_extended_id))
        if codec is not None:
            row.e2e = codec.decode(msg).verdict.value
        return row
