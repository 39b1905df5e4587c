"""Fast encoder of one plain DBC message: the hot path of a node's periodic frames.

``Codec.encode`` goes through cantools (~20-30 us a frame here); a 1 kHz plant sends three IMU
frames a tick and a controller four actuator frames, so that alone was 10 % of a tick.
:class:`FastEncoder` packs little-endian integer signals into an int, with the same rounding
and saturation as ``Codec.encode(..., clip=True)`` (a property test checks the bytes) and
the codec's own alive counter, so frames of one message may go through either.

Written by hand: cantools has no pre-compiled encoder, and bitstruct's is slower than this for
8-64 byte frames with a handful of signals.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Mapping

import can

from bridge import e2e
from bridge.codec import Codec


class FastEncoder:
    """Encode message ``name`` of ``codec`` with E2E; ~5x ``Codec.encode``.

    Raises
    ------
    ValueError
        The message is unknown, not sent by the codec's node, or has a signal this encoder
        does not do (big-endian, float, multiplexed).
    """

    def __init__(self, codec: Codec, name: str) -> None:
        entry = codec._entry(name)
        spec = entry.spec
        if codec.node is not None and codec.node not in spec.senders:
            raise ValueError(f"node {codec.node} does not send {name}: its senders are "
                             f"{list(spec.senders)}")
        odd = [s.name for s in spec.message.signals
               if s.byte_order != "little_endian" or s.is_float or s.is_multiplexer
               or s.multiplexer_ids]
        if odd:
            raise ValueError(f"{name}: no fast encoder for signal(s) {odd}: expected "
                             f"little-endian integer signals without multiplexing")
        self.name = name
        self._entry = entry
        self.frame_id, self.extended, self.length = spec.frame_id, spec.is_extended_id, spec.length
        self.state = entry.state
        self.fd = codec.fd
        self.fields = {
            s.name: (s.start, s.length, s.scale, s.offset,
                     round(((s.minimum if s.minimum is not None else -1e30) - s.offset) / s.scale),
                     round(((s.maximum if s.maximum is not None else 1e30) - s.offset) / s.scale))
            for s in spec.message.signals if s.name not in ("CRC", "Counter")}

    def encode(self, signals: Mapping[str, float]) -> can.Message:
        """The frame of physical ``signals`` (every signal but CRC/Counter), stamped now."""
        v = 0
        try:
            for name, (start, length, scale, offset, lo, hi) in self.fields.items():
                raw = round((signals[name] - offset) / scale)
                raw = lo if raw < lo else hi if raw > hi else raw
                v |= (raw & ((1 << length) - 1)) << start
        except KeyError as exc:
            raise ValueError(f"cannot encode {self.name}: signal {exc} missing: expected "
                             f"{list(self.fields)}") from None
        data = bytearray(v.to_bytes(self.length, "little"))
        entry = self._entry
        counter = entry.tx_counter
        entry.tx_counter = (counter + 1) & 0x0F
        e2e.protect(data, self.state, counter)
        return can.Message(timestamp=time.time(), arbitration_id=self.frame_id,
                           is_extended_id=self.extended, data=data, is_fd=self.fd,
                           bitrate_switch=self.fd, check=False)


def fast_encoders(codec: Codec, sender: str) -> dict[str, FastEncoder]:
    """Fast encoders of the messages ``sender`` sends that have plain signals (a message with
    a multiplexer or choices is left to the codec)."""
    out = {}
    for name in codec.message_names(sender=sender):
        with contextlib.suppress(ValueError):
            out[name] = FastEncoder(codec, name)
    return out
