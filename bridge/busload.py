"""CAN bus load: bits on the wire per frame, with exact bit stuffing, and a sliding-window meter.

A classic frame is built bit by bit (SOF, identifier, control, data, CRC-15 computed as the CAN
controller does) and its stuff bits are counted exactly (after five equal bits the controller
inserts the complement, which starts the next run). For CAN FD the dynamic stuffing up to the
end of the data field is exact too; the stuff-count and CRC-17/21 fields use fixed stuff bits
(one every four bits, ISO 11898-1:2015), whose number does not depend on their values, so the
count is exact without computing the FD CRC. Arbitration-phase bits are timed at the nominal
bitrate, data-phase bits (BRS to CRC delimiter) at the data bitrate when ``bitrate_switch``.

Hand-written: python-can and cantools do not model the bits on the wire.

On ``udp_multicast`` and ``virtual`` buses there is no wire: the load is what the same traffic
would put on a real bus at the configured bitrate.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import can

DEFAULT_BITRATE = 1_000_000  # classic CAN at 500 Hz needs it: see docs/bridge-codec.md
DEFAULT_DATA_BITRATE = 2_000_000
_TAIL_BITS = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter, EOF, intermission
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def crc15(bits: Iterable[int]) -> int:
    """CAN CRC-15 (polynomial 0x4599) of a bit sequence, as ISO 11898-1 defines it."""
    crc = 0
    for bit in bits:
        nxt = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def stuff_positions(bits: list[int]) -> list[int]:
    """Indices (into ``bits``) after which a stuff bit is inserted."""
    out = []
    run_bit, run = -1, 0
    for i, bit in enumerate(bits):
        if bit == run_bit:
            run += 1
        else:
            run_bit, run = bit, 1
        if run == 5:
            out.append(i)
            run_bit, run = 1 - bit, 1  # the stuff bit starts the next run
    return out


def _header(arbitration_id: int, extended: bool, fd: bool, brs: bool) -> list[int]:
    if extended:
        bits = [0, *_bits(arbitration_id >> 18, 11), 1, 1, *_bits(arbitration_id & 0x3FFFF, 18)]
    else:
        bits = [0, *_bits(arbitration_id, 11)]
    if fd:  # RRS, (IDE for base), FDF, res, BRS
        return bits + ([0] if extended else [0, 0]) + [1, 0, int(brs)]
    return [*bits, 0, 0, 0]  # RTR, IDE (r1 when extended), r0


@dataclass(frozen=True)
class FrameBits:
    """Bits of one frame on the wire (including stuff bits and the 3-bit intermission).

    Attributes
    ----------
    nominal : int
        Bits timed at the nominal (arbitration) bitrate.
    data : int
        Bits timed at the data bitrate (CAN FD with bitrate switch; else 0).
    """

    nominal: int
    data: int

    def time_s(self, bitrate: float, data_bitrate: float | None = None) -> float:
        """Duration on the wire (s) at ``bitrate`` (bit/s) and ``data_bitrate`` (bit/s)."""
        return self.nominal / bitrate + self.data / (data_bitrate or bitrate)


def frame_bits(msg: can.Message) -> FrameBits:
    """Exact bits of ``msg`` on the wire (see the module docstring)."""
    data = bytes(msg.data)
    if msg.is_fd:
        return _fd_frame_bits(msg.arbitration_id, msg.is_extended_id, data, msg.bitrate_switch)
    dlc = msg.dlc if msg.is_remote_frame else len(data)
    head = _header(msg.arbitration_id, msg.is_extended_id, False, False)
    if msg.is_remote_frame:
        head[-3] = 1  # RTR (the same position in base and extended headers)
        payload: list[int] = []
    else:
        payload = [b for byte in data for b in _bits(byte, 8)]
    body = head + _bits(min(dlc, 15), 4) + payload
    body += _bits(crc15(body), 15)
    return FrameBits(len(body) + len(stuff_positions(body)) + _TAIL_BITS, 0)


def _fd_frame_bits(arbitration_id: int, extended: bool, data: bytes, brs: bool) -> FrameBits:
    n = len(data)
    code = next((i for i, length in enumerate(_FD_LENGTHS) if length >= n), 15)
    length = _FD_LENGTHS[code]
    data = data.ljust(length, b"\x00")
    head = _header(arbitration_id, extended, True, brs)  # ends with BRS
    rest = [0, *_bits(code, 4)] + [b for byte in data for b in _bits(byte, 8)]  # ESI, DLC, data
    body = head + rest
    stuffs = stuff_positions(body)
    head_stuffs = sum(1 for i in stuffs if i < len(head))
    crc_len = 17 if length <= 16 else 21
    crc_field = 4 + crc_len + -(-(4 + crc_len) // 4)  # stuff count + CRC + fixed stuff bits
    nominal = len(head) + head_stuffs + _TAIL_BITS
    fast = len(rest) + len(stuffs) - head_stuffs + crc_field
    if not brs:
        return FrameBits(nominal + fast, 0)
    return FrameBits(nominal, fast)


def worst_case_classic_bits(length: int, extended: bool = False) -> int:
    """Upper bound of a classic data frame's bits (the textbook worst-case stuffing)."""
    stuffed = (54 if extended else 34) + 8 * length
    return stuffed + (stuffed - 1) // 4 + _TAIL_BITS


class BusLoadMeter:
    """Bus load over a sliding time window.

    The exact bits of a frame (:func:`frame_bits`: stuffing over the CRC) cost ~100 us in
    Python, more than a monitor can spend on a 500 Hz bench's ~4,000 frames/s. So each kind
    of frame (ID, format, length) is counted exactly for its first ``exact_frames`` frames and
    at their mean duration after that: stuffing moves a frame by a few bits, so the load is
    off by well under 1 %.

    Parameters
    ----------
    bitrate, data_bitrate : float
        Nominal and CAN FD data bitrates (bit/s).
    window_s : float
        Window length (s).
    exact_frames : int or None
        Frames of each kind counted exactly; None: every frame.
    """

    def __init__(
        self,
        bitrate: float = DEFAULT_BITRATE,
        data_bitrate: float = DEFAULT_DATA_BITRATE,
        window_s: float = 1.0,
        exact_frames: int | None = 32,
    ) -> None:
        if not (bitrate > 0 and data_bitrate > 0 and window_s > 0):
            raise ValueError(
                f"bus load meter: bitrate={bitrate!r}, data_bitrate={data_bitrate!r},"
                f" window_s={window_s!r}: expected numbers > 0"
            )
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        self.window_s = window_s
        self.exact_frames = exact_frames
        self._frames: deque[tuple[float, float]] = deque()
        self._busy = 0.0
        self._kinds: dict[tuple[int, bool, bool, bool, bool, int], list[float]] = {}

    def duration_s(self, msg: can.Message) -> float:
        """Time on the wire (s) of ``msg``: exact, or its kind's mean (see the class)."""
        if self.exact_frames is None:
            return frame_bits(msg).time_s(self.bitrate, self.data_bitrate)
        key = (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.bitrate_switch,
               msg.is_remote_frame, msg.dlc if msg.is_remote_frame else len(msg.data))
        seen = self._kinds.setdefault(key, [0.0, 0.0])  # count, sum of durations
        if seen[0] >= self.exact_frames:
            return seen[1] / seen[0]
        duration = frame_bits(msg).time_s(self.bitrate, self.data_bitrate)
        seen[0] += 1
        seen[1] += duration
        return duration

    def add(self, msg: can.Message, t: float | None = None) -> float:
        """Account for a frame at ``t`` (default ``msg.timestamp``); returns its duration (s)."""
        duration = self.duration_s(msg)
        self._frames.append((msg.timestamp if t is None else t, duration))
        self._busy += duration
        return duration

    def load(self, now: float) -> float:
        """Fraction (0..1+, can exceed 1 on an overloaded virtual bus) busy in the last window."""
        while self._frames and self._frames[0][0] <= now - self.window_s:
            self._busy -= self._frames.popleft()[1]
        return max(0.0, self._busy) / self.window_s


def periodic_load(
    frames_per_second: Iterable[tuple[can.Message, float]],
    bitrate: float = DEFAULT_BITRATE,
    data_bitrate: float = DEFAULT_DATA_BITRATE,
) -> float:
    """Load (fraction) of sample frames each sent at a rate (Hz): sum of rate * duration."""
    return sum(rate * frame_bits(m).time_s(bitrate, data_bitrate) for m, rate in frames_per_second)
