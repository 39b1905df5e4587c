"""Fuzz the frame decoder: ``bridge.codec.Codec.decode`` never raises and always gives a Verdict.

Three harnesses per bus profile: random frames (any ID, length, flags, data), frames of a known
ID with a correct E2E CRC written over random data (so they reach the cantools decode), and
CRC-valid frames with one flipped bit (the CRC-8 must catch every one).
"""

from __future__ import annotations

import math
from typing import Any

import can
import fuzzkit
import pytest
from hypothesis import given
from hypothesis import strategies as st

codec_mod = pytest.importorskip("bridge.codec", reason="bridge/codec.py is not there yet")
e2e = pytest.importorskip("bridge.e2e", reason="bridge/e2e.py is not there yet")
Codec, Verdict = codec_mod.Codec, codec_mod.Verdict
VALID = {Verdict.OK, Verdict.COUNTER_JUMP, Verdict.REPEATED}
CODECS = {fd: Codec(fd=fd) for fd in (False, True)}


def _ids(fd: bool) -> list[int]:
    return sorted(s.frame_id for s in CODECS[fd].specs.values())


@st.composite
def frames(draw: Any, fd: bool) -> can.Message:
    arb = draw(st.one_of(st.sampled_from(_ids(fd)), st.integers(0, 0x7FF),
                         st.integers(0, 0x1FFFFFFF)))
    is_fd = draw(st.booleans())
    data = draw(st.binary(max_size=64 if is_fd else 8))
    return can.Message(
        timestamp=draw(st.floats(allow_nan=True, allow_infinity=True)),
        arbitration_id=arb, is_extended_id=draw(st.booleans()) or arb > 0x7FF,
        is_remote_frame=draw(st.booleans()), is_error_frame=draw(st.booleans()),
        is_fd=is_fd, bitrate_switch=draw(st.booleans()), data=data,
        dlc=draw(st.one_of(st.none(), st.integers(0, 64))), check=False,
    )


def _check(codec: Any, msg: can.Message, harness: str) -> Any:
    fuzzkit.note_input(harness)
    try:
        # the public decode has a catch-all; the inner one must not need it for a Message
        inner = codec._decode(msg)
    except Exception as exc:
        fuzzkit.note_escape(harness, exc, bytes(msg.data))
        raise
    out = codec.decode(msg)
    assert isinstance(out.verdict, Verdict) and isinstance(inner.verdict, Verdict)
    if out.verdict in VALID:
        spec = codec.specs[out.name]
        assert len(msg.data) == spec.length and not msg.is_remote_frame
        assert msg.data[0] == e2e.e2e_crc(msg.data, e2e.data_id_state(spec.data_id))
    else:
        assert out.signals == {}
    return out


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_random_frames_never_raise(fd: bool) -> None:
    codec = Codec(fd=fd)

    @fuzzkit.FUZZ
    @given(st.lists(frames(fd), min_size=1, max_size=8))
    def run(msgs: list[can.Message]) -> None:
        for m in msgs:
            _check(codec, m, f"decode.random.{'fd' if fd else 'classic'}")

    run()


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_crc_valid_random_payloads_decode(fd: bool) -> None:
    codec = Codec(fd=fd)
    specs = list(codec.specs.values())

    @fuzzkit.FUZZ
    @given(st.sampled_from(specs), st.data())
    def run(spec: Any, data: Any) -> None:
        payload = bytearray(data.draw(st.binary(min_size=spec.length, max_size=spec.length)))
        payload[0] = e2e.e2e_crc(payload, e2e.data_id_state(spec.data_id))
        msg = can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.is_extended_id,
                          data=payload, is_fd=spec.length > 8)
        out = _check(codec, msg, f"decode.crc_valid.{'fd' if fd else 'classic'}")
        assert out.verdict in VALID | {Verdict.DECODE_ERROR}
        assert all(isinstance(v, float | int) and not math.isnan(v) for v in out.signals.values())

    run()


@pytest.mark.parametrize("fd", [False, True], ids=["classic", "fd"])
def test_one_bit_flip_always_caught(fd: bool) -> None:
    rx = Codec(fd=fd)
    codec = rx
    specs = [s for s in codec.specs.values() if s.length >= 2]

    @fuzzkit.FUZZ
    @given(st.sampled_from(specs), st.data())
    def run(spec: Any, data: Any) -> None:
        payload = bytearray(data.draw(st.binary(min_size=spec.length, max_size=spec.length)))
        e2e.protect(payload, e2e.data_id_state(spec.data_id), data.draw(st.integers(0, 15)))
        bit = data.draw(st.integers(0, 8 * spec.length - 1))
        payload[bit // 8] ^= 1 << (bit % 8)
        msg = can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.is_extended_id,
                          data=payload, is_fd=spec.length > 8)
        out = _check(rx, msg, f"decode.bitflip.{'fd' if fd else 'classic'}")
        assert out.verdict == Verdict.CRC_ERROR, (spec.name, bit)

    run()
