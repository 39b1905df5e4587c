"""FastEncoder: the bytes of Codec.encode(clip=True) for every plain message of both profiles."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.codec import Codec
from bridge.fastenc import FastEncoder

SENDERS = ("PLANT", "CONTROLLER", "RIG")


def _plain(fd: bool) -> list[tuple[str, str]]:
    out = []
    for node in SENDERS:
        codec = Codec(node=node, fd=fd)
        for name in codec.message_names(sender=node):
            try:
                FastEncoder(codec, name)
            except ValueError:
                continue
            out.append((node, name))
    return out


CASES = [(fd, node, name) for fd in (False, True) for node, name in _plain(fd)]


def test_every_periodic_message_has_a_fast_encoder() -> None:
    names = {name for _, _, name in CASES}
    assert {"IMU_X", "IMU_Y", "IMU_Z", "ACT_FL", "POST_RR", "PLANT_FD", "CTRL_FD",
            "PLANT_Status"} <= names
    assert "PLANT_Result" not in names  # multiplexed: cantools only


@pytest.mark.parametrize(("fd", "node", "name"), CASES)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_same_bytes_as_the_codec(fd: bool, node: str, name: str, data: st.DataObject) -> None:
    fast_codec, ref = Codec(node=node, fd=fd), Codec(node=node, fd=fd)
    enc = FastEncoder(fast_codec, name)
    spec = ref.spec(name)
    for _ in range(3):  # counters advance alike
        signals = {}
        for s in spec.message.signals:
            if s.name in ("CRC", "Counter"):
                continue
            lo = s.minimum if s.minimum is not None else -1e6
            hi = s.maximum if s.maximum is not None else 1e6
            span = hi - lo
            # in range, on the limits, and beyond them (saturated alike)
            signals[s.name] = data.draw(st.one_of(
                st.floats(lo, hi), st.sampled_from([lo, hi]),
                st.floats(lo - span, hi + span)), label=s.name)
        got, want = enc.encode(signals), ref.encode(name, signals, clip=True)
        assert bytes(got.data) == bytes(want.data), signals
        assert (got.arbitration_id, got.is_fd, got.is_extended_id) == (
            want.arbitration_id, want.is_fd, want.is_extended_id)


def test_shares_the_codec_counter_and_checks_input() -> None:
    codec, rx = Codec(node="PLANT"), Codec(node="CONTROLLER")
    enc = FastEncoder(codec, "IMU_X")
    sig = {"Seq": 1, "AccelX": 0.5, "RollRate": 0.01}
    frames = [enc.encode(sig), codec.encode("IMU_X", sig), enc.encode(sig)]
    assert [rx.decode(m).verdict.value for m in frames] == ["ok", "ok", "ok"]
    with pytest.raises(ValueError, match=r"IMU_X: signal 'RollRate' missing"):
        enc.encode({"Seq": 1, "AccelX": 0.5})
    with pytest.raises(ValueError, match="PLANT does not send ACT_FL"):
        FastEncoder(codec, "ACT_FL")
    with pytest.raises(ValueError, match="no fast encoder"):
        FastEncoder(codec, "PLANT_Result")
    with pytest.raises(ValueError, match="unknown CAN message"):
        FastEncoder(codec, "NOPE")
