"""Decoded-signal records in the MCAP writer process: a logged frame's fields -> its signals.

The nodes hand their frames to the writer raw, with the E2E verdict the node's codec gave them
(:mod:`bridge.mcap_proc`); the writer decodes them through the DBC for the
``/can/decoded/<Message>`` topics, off the node's loop. A frame is decoded when its payload can
be trusted: a frame the node sent (no verdict) or one whose CRC was right (``ok``,
``counter_jump``, ``repeated``, or no verdict); a frame with ``crc_error``, ``wrong_length``,
``unknown_id``, ``decode_error`` or a SecOC rejection is on ``/can/frames`` only, so a plot
never shows a corrupted value. Values are the DBC's physical values (floats), as cantools gives
them, through :func:`bridge.dbc.signal_decoder` (about twice as fast as cantools for plain
messages).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

from bridge.dbc import signal_decoder

#: ``decoder(msg) -> (message name or None, {signal: physical value}, E2E verdict string)``
Decoder = Callable[[can.Message], tuple[str | None, dict[str, float], str]]

#: Verdicts whose payload is decoded (None / "": not checked, e.g. a sent frame).
DECODED_VERDICTS = frozenset({None, "", "ok", "counter_jump", "repeated"})
_EXTENDED = 0x8000_0000


class FrameDecoder:
    """Decode logged frames with the messages of a cantools ``Database``."""

    def __init__(self, db: Any) -> None:
        self._by_key = {
            m.frame_id | (_EXTENDED if m.is_extended_frame else 0):
                (m.name, m.length, signal_decoder(m))
            for m in db.messages}

    def decode(self, ident: int, extended: bool, remote: bool, error: bool, data: bytes,
               verdict: str | None) -> tuple[str, dict[str, float]] | None:
        """``(message name, {signal: physical value})`` of a frame, or None when it is not
        decoded (unknown ID, remote or error frame, wrong length, untrusted verdict)."""
        if verdict not in DECODED_VERDICTS or remote or error:
            return None
        entry = self._by_key.get(ident | (_EXTENDED if extended else 0))
        if entry is None or len(data) != entry[1]:
            return None
        try:
            values = entry[2](data)
        except Exception:  # a payload cantools cannot decode (e.g. an unknown multiplexer)
            return None
        return entry[0], {k: float(v) for k, v in values.items()}


def cantools_decoder(db: Any) -> Decoder:
    """A :data:`Decoder` over a plain cantools ``Database`` (no E2E: verdict ``""``)."""

    def decode(msg: can.Message) -> tuple[str | None, dict[str, float], str]:
        if msg.is_error_frame or msg.is_remote_frame:
            return None, {}, ""
        try:
            message = db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            return None, {}, ""
        try:
            values = message.decode(bytes(msg.data), decode_choices=False)
        except Exception:  # cantools raises several types on bad length/mux
            return message.name, {}, "undecodable"
        return message.name, {k: float(v) for k, v in values.items()}, ""

    return decode
