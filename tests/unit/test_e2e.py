"""CRC-8 SAE J1850 and E2E helpers, cross-checked against crccheck."""

from __future__ import annotations

import crccheck.crc
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge import e2e


def test_check_value_of_crc8_sae_j1850() -> None:
    assert e2e.crc8_j1850(b"123456789") == 0x4B


@settings(derandomize=True, max_examples=300)
@given(st.binary(min_size=0, max_size=70))
def test_table_crc_equals_crccheck(data: bytes) -> None:
    assert e2e.crc8_j1850(data) == crccheck.crc.Crc8SaeJ1850.calc(data)


@settings(derandomize=True, max_examples=300)
@given(st.integers(0, 0xFFFF), st.sampled_from([8, 12, 64]), st.data())
def test_e2e_crc_covers_data_id_and_payload(data_id: int, n: int, data: st.DataObject) -> None:
    payload = bytearray(data.draw(st.binary(min_size=n, max_size=n)))
    state = e2e.data_id_state(data_id)
    expected = crccheck.crc.Crc8SaeJ1850.calc(
        bytes([data_id & 0xFF, data_id >> 8]) + bytes(payload[1:])
    )
    assert e2e.e2e_crc(payload, state) == expected
    e2e.protect(payload, state, 9)
    assert e2e.check(payload, state)
    assert e2e.counter_of(payload) == 9


def test_every_single_bit_flip_is_detected() -> None:
    state = e2e.data_id_state(0x1018)
    payload = e2e.protect(bytearray(b"\x00\x00\x11\x22\x33\x44\x55\x66"), state, 3)
    for bit in range(64):
        flipped = bytearray(payload)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert not e2e.check(flipped, state), bit


def test_another_data_id_is_detected() -> None:
    payload = e2e.protect(bytearray(8), e2e.data_id_state(0x1010), 0)
    assert not e2e.check(payload, e2e.data_id_state(0x1011))


def test_counter_delta_wraps() -> None:
    assert e2e.counter_delta(15, 0) == 1
    assert e2e.counter_delta(3, 3) == 0
    assert e2e.counter_delta(14, 2) == 4


def test_bad_data_id_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="data ID 70000"):
        e2e.data_id_state(70000)


def test_long_payload_crc_through_anycrc_equals_the_table_loop() -> None:
    import random

    from bridge import e2e

    rng = random.Random(5)
    for _ in range(2000):
        n = rng.choice([12, 16, 20, 24, 32, 48, 64])
        payload = bytearray(rng.randbytes(n))
        state = rng.randrange(256)
        assert e2e.e2e_crc(payload, state) == e2e.crc8_j1850(memoryview(payload)[1:], state)
