"""Codec: round trips, E2E verdicts, timeouts, robustness to garbage."""

from __future__ import annotations

import can
import crccheck.crc
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.codec import Codec, Verdict, signal_decoder
from bridge.dbc import MessageSpec, load_specs

PROFILES = [False, True]


def limits_cases(codec: Codec, name: str) -> list[dict[str, float]]:
    """Signal dicts at the lower limit, upper limit and zero (one per multiplexer value)."""
    msg = codec.spec(name).message
    sigs = [s for s in msg.signals if s.name not in ("CRC", "Counter")]
    mux = [s for s in sigs if s.is_multiplexer]
    cases = []
    mux_values: list[int | None] = [*sorted({v for s in sigs for v in (s.multiplexer_ids or [])})]
    mux_values = mux_values or [None]
    for mv in mux_values:
        chosen = [s for s in sigs if not s.multiplexer_ids or mv in s.multiplexer_ids]
        for pick in ("minimum", "maximum"):
            case = {s.name: getattr(s, pick) for s in chosen}
            for m in mux:
                case[m.name] = mv
            cases.append(case)
    return cases


@pytest.mark.parametrize("fd", PROFILES)
def test_every_message_round_trips_at_its_limits(fd: bool) -> None:
    tx, rx = Codec(fd=fd), Codec(fd=fd)
    for name in tx.message_names():
        for case in limits_cases(tx, name):
            msg = tx.encode(name, case)
            assert msg.is_fd is fd and len(msg.data) == tx.spec(name).length
            out = rx.decode(msg)
            assert out.verdict is Verdict.OK, (name, case)
            assert out.name == name and out.lost == 0
            for sig, value in case.items():
                scale = tx.spec(name).message.get_signal_by_name(sig).scale
                assert out.signals[sig] == pytest.approx(value, abs=scale / 2 + 1e-12), (name, sig)
    assert rx.stats.total(Verdict.OK) > 0 and rx.stats.total(Verdict.CRC_ERROR) == 0


def signal_values(codec: Codec, name: str) -> st.SearchStrategy[dict[str, float]]:
    msg = codec.spec(name).message
    plain = {
        s.name: st.floats(s.minimum, s.maximum, allow_nan=False)
        for s in msg.signals
        if s.name not in ("CRC", "Counter") and not s.multiplexer_ids and not s.is_multiplexer
    }
    return st.fixed_dictionaries(plain)


CLASSIC = Codec()
FD = Codec(fd=True)
PLAIN = [n for n in CLASSIC.message_names() if n != "PLANT_Result"]


@settings(derandomize=True, max_examples=200, deadline=None)
@given(
    st.sampled_from([(CLASSIC, n) for n in PLAIN] + [(FD, n) for n in ("PLANT_FD", "CTRL_FD")]),
    st.data(),
)
def test_random_values_round_trip(case: tuple[Codec, str], data: st.DataObject) -> None:
    codec, name = case
    values = data.draw(signal_values(codec, name))
    rx = Codec(fd=codec.fd)
    out = rx.decode(codec.encode(name, values))
    assert out.verdict is Verdict.OK
    msg = codec.spec(name).message
    for sig, value in values.items():
        scale = msg.get_signal_by_name(sig).scale
        assert abs(out.signals[sig] - value) <= scale / 2 + 1e-9


SPECS = {s.frame_id: s for s in load_specs().values()}


def expected_crc_ok(data: bytes, data_id: int) -> bool:
    return data[0] == crccheck.crc.Crc8SaeJ1850.calc(
        bytes([data_id & 0xFF, data_id >> 8]) + data[1:]
    )


@settings(derandomize=True, max_examples=400, deadline=None)
@given(
    st.sampled_from([*sorted(SPECS), 0x7FF, 0x005, 0x300]),
    st.binary(min_size=0, max_size=9),
    st.booleans(),
)
def test_random_bytes_never_raise_and_are_classified(
    frame_id: int, data: bytes, fix_crc: bool
) -> None:
    codec = Codec()
    spec = SPECS.get(frame_id)
    if fix_crc and spec is not None and len(data) == spec.length:
        crc = crccheck.crc.Crc8SaeJ1850.calc(
            bytes([spec.data_id & 0xFF, spec.data_id >> 8]) + data[1:]
        )
        data = bytes([crc]) + data[1:]
    out = codec.decode(can.Message(arbitration_id=frame_id, is_extended_id=False, data=data))
    if spec is None:
        assert out.verdict is Verdict.UNKNOWN_ID and out.name is None
    elif len(data) != spec.length:
        assert out.verdict is Verdict.WRONG_LENGTH
    elif not expected_crc_ok(data, spec.data_id):
        assert out.verdict is Verdict.CRC_ERROR and out.signals == {}
    elif spec.name == "PLANT_Result" and (data[1] >> 4) > 6:
        assert out.verdict is Verdict.DECODE_ERROR
    else:
        assert out.verdict is Verdict.OK  # first frame of its ID
        assert out.signals == spec.message.decode(data, decode_choices=False)


@settings(derandomize=True, max_examples=300, deadline=None)
@given(st.sampled_from([s for p in (False, True) for s in load_specs(fd=p).values()]), st.data())
def test_fast_decoder_equals_cantools(spec: MessageSpec, data: st.DataObject) -> None:
    payload = data.draw(st.binary(min_size=spec.length, max_size=spec.length))
    try:
        expected = spec.message.decode(payload, decode_choices=False, scaling=True)
    except Exception:
        return  # invalid multiplexer: the codec's DECODE_ERROR path
    got = signal_decoder(spec.message)(bytearray(payload))
    assert got == expected
    assert all(type(got[k]) is type(expected[k]) for k in got)


def test_garbage_message_objects_do_not_raise() -> None:
    codec = Codec()
    assert codec.decode(None).verdict is Verdict.DECODE_ERROR  # type: ignore[arg-type]
    err = can.Message(arbitration_id=0x18, is_error_frame=True, data=b"")
    assert codec.decode(err).verdict is Verdict.UNKNOWN_ID
    rtr = can.Message(arbitration_id=0x18, is_remote_frame=True, dlc=8)
    assert codec.decode(rtr).verdict is Verdict.UNKNOWN_ID
    ext = CLASSIC.encode("IMU_X", {"Seq": 1, "AccelX": 0, "RollRate": 0})
    ext.is_extended_id = True
    assert codec.decode(ext).verdict is Verdict.UNKNOWN_ID


def imu(codec: Codec, seq: int) -> can.Message:
    return codec.encode("IMU_Z", {"Seq": seq, "AccelZ": 9.81, "YawRate": 0.01})


def test_e2e_faults_are_detected() -> None:
    tx, rx = Codec(node="PLANT"), Codec(node="CONTROLLER")
    first = imu(tx, 0)
    assert rx.decode(first).verdict is Verdict.OK
    # same counter again -> REPEATED
    again = rx.decode(first)
    assert again.verdict is Verdict.REPEATED and again.signals["Seq"] == 0
    # bit flip -> CRC error, signals withheld
    m = imu(tx, 1)
    m.data[4] ^= 0x10
    bad = rx.decode(m)
    assert bad.verdict is Verdict.CRC_ERROR and bad.signals == {} and bad.name == "IMU_Z"
    # frames 2, 3 lost -> COUNTER_JUMP with lost == 3 (counter 1 was corrupted, 2 and 3 skipped)
    imu(tx, 2)
    imu(tx, 3)
    jump = rx.decode(imu(tx, 4))
    assert jump.verdict is Verdict.COUNTER_JUMP and jump.lost == 3 and jump.signals["Seq"] == 4
    assert rx.decode(imu(tx, 5)).verdict is Verdict.OK
    # unknown id, wrong DLC
    assert (
        rx.decode(can.Message(arbitration_id=0x7F0, is_extended_id=False, data=bytes(8))).verdict
        is Verdict.UNKNOWN_ID
    )
    short = imu(tx, 6)
    short.data = short.data[:7]
    assert rx.decode(short).verdict is Verdict.WRONG_LENGTH
    st_ = rx.stats.messages["IMU_Z"]
    assert (st_.ok, st_.repeated, st_.crc_error, st_.counter_jump, st_.wrong_length) == (
        2,
        1,
        1,
        1,
        1,
    )
    assert st_.lost == 3 and rx.stats.unknown_ids == {0x7F0: 1}
    assert rx.stats.total(Verdict.UNKNOWN_ID) == 1


def test_counter_wraps_without_false_jumps() -> None:
    tx, rx = Codec(), Codec()
    verdicts = {rx.decode(imu(tx, i % 256)).verdict for i in range(40)}
    assert verdicts == {Verdict.OK}


def test_invalid_multiplexer_is_a_decode_error() -> None:
    tx, rx = Codec(), Codec()
    msg = tx.encode(
        "PLANT_Result", {"Index": 0, "TestId": 1, "HeaveAccPeak": 1, "HeaveAccRms": 0.5}
    )
    msg.data[1] = (msg.data[1] & 0x0F) | (9 << 4)
    from bridge import e2e

    e2e.protect(msg.data, e2e.data_id_state(tx.spec("PLANT_Result").data_id), msg.data[1] & 0x0F)
    assert rx.decode(msg).verdict is Verdict.DECODE_ERROR


def test_encode_errors_are_clear() -> None:
    plant = Codec(node="PLANT")
    with pytest.raises(ValueError, match="does not send ACT_FL"):
        plant.encode("ACT_FL", {"Force": 0, "Mode": 1, "ReplySeq": 0})
    with pytest.raises(ValueError, match="unknown CAN message 'IMU_Q'"):
        plant.encode("IMU_Q", {})
    with pytest.raises(ValueError, match="filled by the codec"):
        plant.encode("IMU_X", {"Seq": 0, "AccelX": 0, "RollRate": 0, "Counter": 3})
    with pytest.raises(ValueError, match="cannot encode IMU_X"):
        plant.encode("IMU_X", {"Seq": 0, "AccelX": 500.0, "RollRate": 0})
    with pytest.raises(ValueError, match="cannot encode IMU_X"):
        plant.encode("IMU_X", {"Seq": 0})
    with pytest.raises(ValueError, match="unknown CAN node"):
        Codec(node="ECU9")
    clipped = Codec().decode(
        plant.encode("IMU_X", {"Seq": 0, "AccelX": 500.0, "RollRate": -9}, clip=True)
    )
    assert clipped.signals["AccelX"] == pytest.approx(163.8375)
    assert clipped.signals["RollRate"] == pytest.approx(-5.24288)


def test_rig_may_send_post_frames() -> None:
    msg = Codec(node="RIG").encode("POST_FL", {"Disp": 0.1, "Vel": -1.0, "ReplySeq": 7})
    assert Codec().decode(msg).signals["Disp"] == pytest.approx(0.1, abs=5e-6)


def test_timeouts() -> None:
    tx, rx = Codec(node="PLANT"), Codec(node="CONTROLLER")
    t0 = 1000.0
    rx.start(t0)
    # expected by CONTROLLER but never seen: late after 3 cycles (IMU 2 ms, PLANT_Status 100 ms)
    assert rx.timeouts(t0 + 0.005) == []
    late = rx.timeouts(t0 + 0.007)
    assert {"IMU_X", "IMU_Y", "IMU_Z"} <= set(late) and "PLANT_Status" not in late
    assert not any(
        n.startswith(("ACT_", "POST_")) for n in late
    )  # CONTROLLER does not receive them
    m = imu(tx, 0)
    m.timestamp = t0 + 0.010
    rx.decode(m)
    assert "IMU_Z" not in rx.timeouts(t0 + 0.015)
    assert "IMU_Z" in rx.timeouts(t0 + 0.017)
    assert rx.stats.messages["IMU_Z"].timeouts == 2  # two onsets: before the frame and after it
    assert "PLANT_Status" in rx.timeouts(t0 + 0.301)
    # a passive codec only reports what it has seen
    mon = Codec()
    mon.decode(m)
    assert mon.timeouts(t0 + 1.0) == ["IMU_Z"]
    with pytest.raises(ValueError, match="k=0"):
        mon.timeouts(t0, k=0)


def test_lookup_api() -> None:
    c = Codec()
    assert c.frame_id("ACT_FL") == 0x010 and c.cycle_time_s("IMU_X") == pytest.approx(0.002)
    assert c.cycle_time_s("BENCH_Command") == 0.0
    assert c.message_names(sender="RIG") == [
        "POST_FL",
        "POST_FR",
        "POST_RL",
        "POST_RR",
        "BENCH_Command",
        "AUTH_RIG",
    ]
    assert "BENCH_Command" not in c.message_names(periodic=True)
    c.decode(imu(Codec(), 0))
    c.reset_stats()
    assert c.stats.messages["IMU_Z"].frames == 0
