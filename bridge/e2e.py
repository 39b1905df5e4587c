"""AUTOSAR-style end-to-end (E2E) protection: CRC-8 SAE J1850 with a data ID and a 4-bit counter.

Layout used by every frame of ``dbc/suspension.dbc`` (close to AUTOSAR E2E Profile 1, data ID
mode "both bytes"):

- byte 0: ``CRC`` = CRC-8/SAE-J1850 (polynomial 0x1D, init 0xFF, final XOR 0xFF, not reflected)
  over the two bytes of the message's 16-bit data ID (low byte first) followed by payload bytes
  1..n-1;
- byte 1, bits 0..3: ``Counter``, the alive counter, +1 mod 16 per sent frame.

Why hand-written: ``cantools.autosar.end_to_end`` (cantools 45) implements only profiles 2 and 5,
whose CRCs are CRC-8H2F (polynomial 0x2F) and CRC-16, and it needs AUTOSAR ARXML metadata;
``crccheck.crc.Crc8SaeJ1850`` has the right CRC but its generic per-byte loop costs several
microseconds per frame. Long (CAN FD) payloads use ``anycrc`` (a C CRC library, 0.9 us for 63
bytes against 5.9 us for the table loop here), started from INIT and corrected to the data-ID
state by linearity. For classic frames this module precomputes a 256-entry table, a
65,536-entry two-byte table and, per data ID, the CRC state after the data ID bytes, so checking
an 8-byte classic frame is four table look-ups. The tests cross-check it against ``crccheck``.

For 64-byte CAN FD frames a CRC-8 is weak (AUTOSAR would use profile 5/7, CRC-16/32); the bench
keeps CRC-8 there for one uniform layout, see ``docs/bridge-codec.md``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import anycrc

POLY = 0x1D
INIT = 0xFF
XOR_OUT = 0xFF
COUNTER_MODULO = 16
#: Payloads at least this long (CAN FD) go through anycrc's C implementation.
_LONG = 12
_ANYCRC = anycrc.Model("CRC8-SAE-J1850")


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


TABLE: tuple[int, ...] = _make_table()
# TABLE2[(a << 8) | b] is the CRC register after feeding bytes a then b into a zero register;
# feeding (x, y) into register r is TABLE2[((r ^ x) << 8) | y].
TABLE2: tuple[int, ...] = tuple(TABLE[TABLE[a] ^ b] for a in range(256) for b in range(256))


def crc8_j1850(data: bytes | bytearray | memoryview, register: int = INIT) -> int:
    """CRC-8/SAE-J1850 of ``data`` (check value of ``b"123456789"`` is 0x4B).

    Parameters
    ----------
    data : bytes-like, shape (n,)
        The bytes to protect.
    register : int
        Start value of the CRC register (``INIT`` for a plain CRC; a data-ID start state from
        :func:`data_id_state` for E2E).

    Returns
    -------
    int
        The CRC, 0..255, after the final XOR.
    """
    crc = register
    t2 = TABLE2
    it = iter(data)
    for a, b in zip(it, it, strict=False):  # two bytes per look-up
        crc = t2[((crc ^ a) << 8) | b]
    if len(data) % 2:
        crc = TABLE[crc ^ data[-1]]
    return crc ^ XOR_OUT


def data_id_state(data_id: int) -> int:
    """CRC register after feeding a 16-bit data ID (low byte, then high byte) into ``INIT``."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID {data_id!r} is out of range: expected 0..65535")
    return TABLE2[((INIT ^ (data_id & 0xFF)) << 8) | (data_id >> 8)]


def e2e_crc(payload: bytes | bytearray | memoryview, state: int) -> int:
    """E2E CRC of a frame: CRC over the data ID (as ``state``) and ``payload[1:]``.

    Parameters
    ----------
    payload : bytes-like, shape (n,), n >= 2
        The whole frame payload; byte 0 (the CRC itself) is skipped.
    state : int
        :func:`data_id_state` of the message's data ID.
    """
    if len(payload) == 8:  # classic frame, unrolled: the hot path
        t2 = TABLE2
        crc = t2[((state ^ payload[1]) << 8) | payload[2]]
        crc = t2[((crc ^ payload[3]) << 8) | payload[4]]
        crc = t2[((crc ^ payload[5]) << 8) | payload[6]]
        return TABLE[crc ^ payload[7]] ^ XOR_OUT
    n = len(payload) - 1
    if n >= _LONG:  # CAN FD: anycrc's C loop from INIT, corrected to the data-ID start state
        return _ANYCRC.calc(bytes(payload[1:])) ^ _zero_shift(n)[state]
    return crc8_j1850(memoryview(payload)[1:], state)


def _shift_zeros(register: int, n: int) -> int:
    """CRC register after feeding ``n`` zero bytes from ``register``."""
    for _ in range(n):
        register = TABLE[register]
    return register


@functools.cache
def _zero_shift(n: int) -> tuple[int, ...]:
    """``corr[r]`` so that the CRC from start state ``r`` is the CRC from ``INIT`` XOR ``corr[r]``.

    The CRC register is linear over GF(2): after ``n`` bytes from ``r`` it is
    ``Z^n(r) ^ G(data)``, ``Z^n`` being ``n`` zero bytes; so the two start states differ by
    ``Z^n(INIT) ^ Z^n(r)`` whatever the data.
    """
    base = _shift_zeros(INIT, n)
    return tuple(base ^ _shift_zeros(r, n) for r in range(256))


def protect(payload: bytearray, state: int, counter: int) -> bytearray:
    """Write ``counter`` into byte 1 bits 0..3 and the E2E CRC into byte 0, in place.

    Returns
    -------
    bytearray
        ``payload`` itself.
    """
    payload[1] = (payload[1] & 0xF0) | (counter & 0x0F)
    payload[0] = e2e_crc(payload, state)
    return payload


def check(payload: bytes | bytearray | memoryview, state: int) -> bool:
    """True if byte 0 of ``payload`` is its correct E2E CRC."""
    return len(payload) >= 2 and payload[0] == e2e_crc(payload, state)


def counter_of(payload: Sequence[int]) -> int:
    """Alive counter of a protected frame (byte 1, bits 0..3)."""
    return payload[1] & 0x0F


def counter_delta(previous: int, current: int) -> int:
    """Counter steps from ``previous`` to ``current`` modulo 16: 1 is the next frame, 0 a repeat."""
    return (current - previous) % COUNTER_MODULO
