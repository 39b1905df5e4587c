"""What the receive path reports: frame verdicts, decoded frames, receive statistics.

Kept apart from :mod:`bridge.codec` so that consumers (loggers, monitors, nodes) can use the
types without the codec, and so each module keeps to one job.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any


class Verdict(enum.Enum):
    """Classification of one received frame (see the module docstring)."""

    OK = "ok"
    CRC_ERROR = "crc_error"
    COUNTER_JUMP = "counter_jump"
    REPEATED = "repeated"
    UNKNOWN_ID = "unknown_id"
    WRONG_LENGTH = "wrong_length"
    DECODE_ERROR = "decode_error"


VALID_VERDICTS = frozenset({Verdict.OK, Verdict.COUNTER_JUMP})
"""Verdicts whose frame is fresh, trustworthy data (they reset the timeout)."""


@dataclass(frozen=True, slots=True)
class Decoded:
    """Result of :meth:`Codec.decode`.

    Attributes
    ----------
    name : str or None
        Message name, None for an unknown ID.
    signals : dict
        Physical values by signal name (empty unless CRC and length were right).
    verdict : Verdict
    lost : int
        Frames lost before this one (COUNTER_JUMP only, modulo 16), else 0.
    timestamp : float
        ``msg.timestamp`` of the frame (s).
    """

    name: str | None
    signals: dict[str, float]
    verdict: Verdict
    lost: int
    timestamp: float

    @property
    def valid(self) -> bool:
        """True for fresh, trustworthy data (OK or COUNTER_JUMP)."""
        return self.verdict in VALID_VERDICTS


_new_object = object.__new__
_SET_NAME, _SET_SIGNALS, _SET_VERDICT, _SET_LOST, _SET_TIMESTAMP = (
    Decoded.__dict__[f].__set__ for f in ("name", "signals", "verdict", "lost", "timestamp")
)


def _decoded(name: str | None, signals: Any, verdict: Verdict, lost: int, ts: float) -> Decoded:
    """Build a :class:`Decoded` through its slots: the frozen ``__init__`` costs ~0.5 us more."""
    d = _new_object(Decoded)
    _SET_NAME(d, name)
    _SET_SIGNALS(d, signals)
    _SET_VERDICT(d, verdict)
    _SET_LOST(d, lost)
    _SET_TIMESTAMP(d, ts)
    return d


@dataclass
class MessageStats:
    """Receive counters of one message.

    Attributes
    ----------
    ok, counter_jump, repeated, crc_error, wrong_length, decode_error : int
        Frames per verdict (also as :attr:`counts`).
    lost : int
        Sum of ``lost`` over COUNTER_JUMP frames.
    timeouts : int
        Times :meth:`Codec.timeouts` found the message newly timed out.
    first_seen, last_seen, last_valid : float or None
        Timestamps (s) of the first and last frame with this ID and of the last valid frame.
    last_signals : dict
        Signals of the last valid frame.
    """

    ok: int = 0
    counter_jump: int = 0
    repeated: int = 0
    crc_error: int = 0
    wrong_length: int = 0
    decode_error: int = 0
    lost: int = 0
    timeouts: int = 0
    first_seen: float | None = None
    last_seen: float | None = None
    last_valid: float | None = None
    last_signals: dict[str, float] = field(default_factory=dict)

    @property
    def counts(self) -> dict[Verdict, int]:
        """Frames per verdict (UNKNOWN_ID is always 0 for a known message)."""
        return {v: getattr(self, v.value, 0) for v in Verdict}

    @property
    def frames(self) -> int:
        """All frames received with this ID."""
        return (
            self.ok
            + self.counter_jump
            + self.repeated
            + self.crc_error
            + self.wrong_length
            + self.decode_error
        )


@dataclass
class CodecStats:
    """Receive counters of a :class:`Codec`: ``messages[name]`` and the unknown IDs seen."""

    messages: dict[str, MessageStats]
    unknown_ids: dict[int, int] = field(default_factory=dict)

    def total(self, verdict: Verdict) -> int:
        """Frames with ``verdict`` over all messages (UNKNOWN_ID: over all unknown IDs)."""
        if verdict is Verdict.UNKNOWN_ID:
            return sum(self.unknown_ids.values())
        return sum(getattr(s, verdict.value) for s in self.messages.values())
