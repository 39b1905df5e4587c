"""Encode and decode the bench's CAN frames with AUTOSAR-style E2E protection.

The codec wraps the cantools messages of one bus profile of ``dbc/suspension.dbc`` (classic CAN
or CAN FD, see :mod:`bridge.dbc`). Users pass physical values by signal name; the ``CRC`` and
``Counter`` signals are filled by :meth:`Codec.encode` (see :mod:`bridge.e2e`). :meth:`Codec.decode`
never raises: it checks the length, then the CRC on the raw bytes, then the alive counter, then
decodes with cantools, and classifies the frame with a :class:`Verdict`:

=============  ==================================================================  ==========
verdict        meaning                                                             signals
=============  ==================================================================  ==========
OK             CRC right, counter +1 (or first frame seen)                         decoded
COUNTER_JUMP   CRC right, counter skipped ``lost`` (1..14) frames (mod 16)          decoded
REPEATED       CRC right, same counter as the previous frame (stale data)          decoded
CRC_ERROR      CRC wrong (bit error, wrong data ID)                                empty
UNKNOWN_ID     no message of this profile has the ID (or it is a remote/error frame)  empty
WRONG_LENGTH   data length is not the DBC length                                   empty
DECODE_ERROR   CRC right but cantools could not decode (e.g. unknown multiplexer)  empty
=============  ==================================================================  ==========

Decoded signals include ``CRC`` and ``Counter`` as raw integers. ``lost`` counts frames missing
before a COUNTER_JUMP frame; it is known modulo 16 only (a gap of 17 frames looks like 1).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import can
from cantools.database.errors import EncodeError

from bridge import e2e
from bridge.dbc import E2E_SIGNALS, MessageSpec, SignalDecoder, load_specs, signal_decoder
from bridge.verdicts import (
    VALID_VERDICTS,
    CodecStats,
    Decoded,
    MessageStats,
    Verdict,
    _decoded,
)

__all__ = [
    "VALID_VERDICTS",
    "Codec",
    "CodecStats",
    "Decoded",
    "MessageStats",
    "SignalDecoder",
    "Verdict",
    "signal_decoder",
]

_EXTENDED = 0x8000_0000


_OK = Verdict.OK
_COUNTER_JUMP = Verdict.COUNTER_JUMP
_REPEATED = Verdict.REPEATED
class _Entry:
    """Per-message precomputed state for the hot paths."""

    __slots__ = (
        "decode",
        "length",
        "limits",
        "name",
        "rx_counter",
        "spec",
        "state",
        "stats",
        "timed_out",
        "tx_counter",
    )

    def __init__(self, spec: MessageSpec, stats: MessageStats) -> None:
        self.spec = spec
        self.name = spec.name
        self.length = spec.length
        self.state = e2e.data_id_state(spec.data_id)
        self.decode = signal_decoder(spec.message)
        self.stats = stats
        self.rx_counter: int | None = None
        self.tx_counter = 0
        self.timed_out = False
        self.limits = {
            s.name: (s.minimum, s.maximum)
            for s in spec.message.signals
            if s.name not in E2E_SIGNALS
        }


class Codec:
    """Encoder/decoder of one bus profile with E2E protection and receive statistics.

    Parameters
    ----------
    dbc_path : path or None
        DBC file; None for ``dbc/suspension.dbc``.
    fd : bool
        Use the CAN FD profile (PLANT_FD, CTRL_FD, ...) and send FD frames.
    node : str or None
        The node this codec belongs to (``PLANT``, ``CONTROLLER``, ``RIG``). When given,
        :meth:`encode` refuses messages the node does not send, and :meth:`timeouts` also
        reports periodic messages the node receives but has never seen.

    Attributes
    ----------
    stats : CodecStats
        Per-message verdict counters, filled by :meth:`decode`.
    """

    def __init__(
        self, dbc_path: Path | None = None, *, fd: bool = False, node: str | None = None
    ) -> None:
        self.fd = fd
        self.specs = load_specs(dbc_path, fd=fd)
        nodes = {n for s in self.specs.values() for n in (*s.senders, *s.receivers)}
        if node is not None and node not in nodes:
            raise ValueError(f"unknown CAN node {node!r}: expected one of {sorted(nodes)}")
        self.node = node
        self.stats = CodecStats(messages={name: MessageStats() for name in self.specs})
        self._by_name = {
            name: _Entry(s, self.stats.messages[name]) for name, s in self.specs.items()
        }
        self._by_key = {
            (e.spec.frame_id | (_EXTENDED if e.spec.is_extended_id else 0)): e
            for e in self._by_name.values()
        }
        self._t_ref: float | None = None

    # ---------------------------------------------------------------- lookup
    def message_names(
        self, *, sender: str | None = None, periodic: bool | None = None
    ) -> list[str]:
        """Message names of this profile in frame-ID order, optionally filtered."""
        return [
            s.name
            for s in self.specs.values()
            if (sender is None or sender in s.senders)
            and (periodic is None or (s.cycle_time_s is not None) == periodic)
        ]

    def spec(self, name: str) -> MessageSpec:
        """The :class:`~bridge.dbc.MessageSpec` of ``name`` (ValueError if unknown)."""
        return self._entry(name).spec

    def cycle_time_s(self, name: str) -> float:
        """``GenMsgCycleTime`` of ``name`` in seconds; 0.0 for an event message."""
        return self._entry(name).spec.cycle_time_s or 0.0

    def frame_id(self, name: str) -> int:
        """Arbitration ID of ``name``."""
        return self._entry(name).spec.frame_id

    def _entry(self, name: str) -> _Entry:
        try:
            return self._by_name[name]
        except KeyError:
            profile = "CAN FD" if self.fd else "classic CAN"
            raise ValueError(
                f"unknown CAN message {name!r} in the {profile} profile:"
                f" expected one of {list(self._by_name)}"
            ) from None

    # ---------------------------------------------------------------- encode
    def encode(self, name: str, signals: Mapping[str, float], *, clip: bool = False) -> can.Message:
        """Encode one frame, filling the alive counter and the CRC.

        Parameters
        ----------
        name : str
            Message name.
        signals : mapping of str to float
            Physical values (SI units of the DBC) of every signal except ``CRC``/``Counter``; a
            multiplexed message takes the multiplexer and the signals it selects.
        clip : bool
            Saturate values to the DBC limits instead of raising.

        Raises
        ------
        ValueError
            Unknown message, a message this node does not send, a missing/unknown signal, a
            value outside the DBC limits (unless ``clip``), or a CRC/Counter value passed in.
        """
        entry = self._entry(name)
        spec = entry.spec
        if self.node is not None and self.node not in spec.senders:
            raise ValueError(
                f"node {self.node} does not send {name}: its senders are {list(spec.senders)}"
            )
        values: dict[str, Any] = dict(signals)
        for reserved in E2E_SIGNALS:
            if reserved in values:
                raise ValueError(
                    f"{name}: signal {reserved} is filled by the codec; do not pass it"
                )
        if clip:
            for sig, value in values.items():
                lo, hi = entry.limits.get(sig, (None, None))
                if lo is not None and value < lo:
                    values[sig] = lo
                elif hi is not None and value > hi:
                    values[sig] = hi
        values["CRC"] = 0
        values["Counter"] = 0
        try:
            data = bytearray(spec.message.encode(values, scaling=True, padding=False, strict=True))
        except (EncodeError, KeyError, TypeError, ValueError) as exc:
            unknown = sorted(set(signals) - set(spec.signal_names))  # named first: the likely typo
            if unknown:
                raise ValueError(f"cannot encode {name}: unknown signal(s) {unknown}: expected "
                                 f"{list(spec.signal_names)}") from None
            raise ValueError(f"cannot encode {name} from {dict(signals)!r}: {exc}") from None
        counter = entry.tx_counter
        entry.tx_counter = (counter + 1) & 0x0F
        e2e.protect(data, entry.state, counter)
        return can.Message(
            timestamp=time.time(),
            arbitration_id=spec.frame_id,
            is_extended_id=spec.is_extended_id,
            data=data,
            is_fd=self.fd,
            bitrate_switch=self.fd,
        )

    # ---------------------------------------------------------------- decode
    def decode(self, msg: can.Message) -> Decoded:
        """Check and decode one frame; never raises (see the module docstring for verdicts)."""
        try:
            return self._decode(msg)
        except Exception:  # a malformed Message object: classify, never raise
            ts = getattr(msg, "timestamp", 0.0)
            return Decoded(None, {}, Verdict.DECODE_ERROR, 0, ts if isinstance(ts, float) else 0.0)

    def _decode(self, msg: can.Message) -> Decoded:
        ts = msg.timestamp
        key = msg.arbitration_id | (_EXTENDED if msg.is_extended_id else 0)
        entry = self._by_key.get(key)
        if entry is None or msg.is_error_frame or msg.is_remote_frame:
            self.stats.unknown_ids[key] = self.stats.unknown_ids.get(key, 0) + 1
            return Decoded(None, {}, Verdict.UNKNOWN_ID, 0, ts)
        st = entry.stats
        st.last_seen = ts
        if st.first_seen is None:
            st.first_seen = ts
        data = msg.data
        name = entry.name
        if len(data) != entry.length:
            st.wrong_length += 1
            return Decoded(name, {}, Verdict.WRONG_LENGTH, 0, ts)
        if data[0] != e2e.e2e_crc(data, entry.state):
            st.crc_error += 1
            return Decoded(name, {}, Verdict.CRC_ERROR, 0, ts)
        counter = data[1] & 0x0F
        last = entry.rx_counter
        entry.rx_counter = counter
        try:
            signals = entry.decode(data)
        except Exception:
            st.decode_error += 1
            return Decoded(name, {}, Verdict.DECODE_ERROR, 0, ts)
        if last is None or ((counter - last) & 0x0F) == 1:
            st.ok += 1
            st.last_valid = ts
            st.last_signals = signals
            return _decoded(name, signals, _OK, 0, ts)
        lost = ((counter - last) & 0x0F) - 1
        if lost < 0:
            st.repeated += 1
            return _decoded(name, signals, _REPEATED, 0, ts)
        st.counter_jump += 1
        st.lost += lost
        st.last_valid = ts
        st.last_signals = signals
        return _decoded(name, signals, _COUNTER_JUMP, lost, ts)

    # ---------------------------------------------------------------- timeouts
    def start(self, now: float) -> None:
        """Set the time (s, clock of ``msg.timestamp``) from which unseen messages time out."""
        self._t_ref = now

    def timeouts(self, now: float, k: float = 3.0) -> list[str]:
        """Periodic messages without a valid frame within ``k`` cycle times before ``now``.

        Only messages seen by this codec, or (with ``node``) received by the node, count. A
        message never validly received is measured from its first frame, else from
        :meth:`start` or, failing that, from the first call of this method.

        Parameters
        ----------
        now : float
            Current time (s) on the clock of ``msg.timestamp`` (``time.time()`` for python-can).
        k : float
            Timeout in cycle times (> 0).
        """
        if not (k > 0 and math.isfinite(k)):
            raise ValueError(f"timeout factor k={k!r}: expected a finite number > 0")
        if self._t_ref is None:
            self._t_ref = now
        out = []
        for entry in self._by_name.values():
            cycle = entry.spec.cycle_time_s
            if cycle is None:
                continue
            st = entry.stats
            expected = self.node is not None and self.node in entry.spec.receivers
            if st.last_valid is not None:
                ref = st.last_valid
            elif st.first_seen is not None:
                ref = st.first_seen
            elif expected:
                ref = self._t_ref
            else:
                continue
            late = now - ref > k * cycle
            if late:
                out.append(entry.name)
                if not entry.timed_out:
                    st.timeouts += 1
            entry.timed_out = late
        return out

    def reset_stats(self, names: Iterable[str] | None = None) -> None:
        """Forget receive counters and counter state (all messages, or ``names``)."""
        for name in names if names is not None else list(self._by_name):
            entry = self._entry(name)
            entry.stats = self.stats.messages[name] = MessageStats()
            entry.rx_counter = None
            entry.timed_out = False
        if names is None:
            self.stats.unknown_ids.clear()
