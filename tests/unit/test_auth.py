"""bridge.auth: every commanding frame authenticated; forged, replayed, other-run frames refused;
a restarted sender re-admitted at its next epoch."""

from __future__ import annotations

import random

import can
import pytest

from bridge.auth import EPOCH0, AuthPlan, AuthSigner, AuthVerifier
from bridge.authkey import AuthKey, load_auth_key
from bridge.codec import Codec
from bridge.fastenc import FastEncoder

KEY = AuthKey(bytes(range(32)), b"session1")


class Clock:
    def __init__(self, t: float = EPOCH0 + 1000.5) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def pair(node: str = "CONTROLLER", to: str = "PLANT", fd: bool = False, key: AuthKey = KEY,
         clock: Clock | None = None) -> tuple[AuthSigner, AuthVerifier, Codec, Clock]:
    clock = clock or Clock()
    plan = AuthPlan(fd)
    return (AuthSigner(key, plan, node, clock), AuthVerifier(key, plan, to, clock),
            Codec(node=node, fd=fd), clock)


def frames(codec: Codec, name: str, n: int, **sig: float) -> list[can.Message]:
    enc = FastEncoder(codec, name)
    return [enc.encode({**sig}) for _ in range(n)]


def deliver(ver: AuthVerifier, msgs: list[can.Message]) -> tuple[list[can.Message], list[str]]:
    got, why = [], []
    for m in msgs:
        out, reason = ver.accept(m)
        got += out
        if reason:
            why.append(reason)
    return got, why


def act(codec: Codec, n: int = 1, force: float = 100.0) -> list[can.Message]:
    return frames(codec, "ACT_FL", n, ReplySeq=1, Force=force, Mode=1)


def test_signed_frames_pass_and_stay_valid_e2e_frames() -> None:
    sig, ver, codec, _ = pair()
    sent = [m for f in act(codec, 40) for m in sig.outgoing(f)]
    assert sent[0].arbitration_id == 0x24  # AUTH_CTRL sync first
    got, why = deliver(ver, sent)
    assert why == [] and len(got) == len(sent)
    rx = Codec(node="PLANT")
    verdicts = {rx.decode(m).verdict.value for m in got}
    assert verdicts == {"ok"}  # the CRC covers the MAC: any E2E reader takes them as they are
    assert any(m.data[5:] != b"\0\0\0" for m in got if m.arbitration_id == 0x10)


def test_forged_and_replayed_frames_are_refused() -> None:
    sig, ver, codec, _ = pair()
    sent = [m for f in act(codec, 5) for m in sig.outgoing(f)]
    deliver(ver, sent)
    rogue = AuthSigner(AuthKey(bytes(32 * [7])), AuthPlan(), "CONTROLLER", Clock())
    forged = [m for f in act(Codec(node="CONTROLLER"), 5, 5000.0) for m in rogue.outgoing(f)]
    got, why = deliver(ver, forged)
    assert got == [] and set(why) <= {"sync_mac", "mac"} and "mac" in why
    replay = [m for m in sent if m.arbitration_id == 0x10]
    got, why = deliver(ver, replay)  # the same frames again: their counts are used up
    assert got == [] and why == ["mac"] * 5


def test_random_macs_pass_at_the_expected_rate() -> None:
    sig, ver, codec, _ = pair()
    deliver(ver, sig.outgoing(act(codec)[0]))
    rng = random.Random(3)
    enc = FastEncoder(Codec(node="CONTROLLER"), "ACT_FL")
    passed = 0
    for _ in range(3000):  # a 24-bit MAC: 3000 tries pass with probability 0.02 %
        m = enc.encode({"ReplySeq": 1, "Force": 4000.0, "Mode": 1})
        m.data[5:] = rng.randbytes(3)
        from bridge import e2e
        m.data[0] = e2e.e2e_crc(m.data, e2e.data_id_state(4112))
        passed += bool(ver.accept(m)[0])
    assert passed == 0


def test_a_frame_from_another_run_fails_even_with_the_same_key() -> None:
    other = AuthKey(KEY.key, b"session0")  # a shared key file, another run's session
    sig, _, codec, clock = pair(key=other)
    _, ver, _, _ = pair(clock=clock)
    got, why = deliver(ver, [m for f in act(codec, 3) for m in sig.outgoing(f)])
    assert got == [] and why[0] == "sync_mac"


def test_older_epoch_replayed_later_fails() -> None:
    sig, ver, codec, clock = pair()
    old = [m for f in act(codec, 3) for m in sig.outgoing(f)]
    clock.t += 5.0
    new = [m for f in act(codec, 3) for m in sig.outgoing(f)]
    got, why = deliver(ver, new)
    assert why == []
    got, why = deliver(ver, old)  # its sync is older, its frames are of the old epoch
    assert [m for m in got if m.arbitration_id == 0x10] == [] and why == ["stale", *["mac"] * 3]


def test_a_restarted_sender_is_admitted_at_its_next_epoch() -> None:
    sig, ver, codec, clock = pair()
    deliver(ver, [m for f in act(codec, 30) for m in sig.outgoing(f)])
    fresh = AuthSigner(KEY, AuthPlan(), "CONTROLLER", clock)  # same second: same epoch
    codec2 = Codec(node="CONTROLLER")
    got, why = deliver(ver, [m for f in act(codec2, 3) for m in fresh.outgoing(f)])
    assert not [m for m in got if m.arbitration_id == 0x10]  # its counts are behind
    clock.t += 1.0
    got, why = deliver(ver, [m for f in act(codec2, 3) for m in fresh.outgoing(f)])
    assert why == [] and len([m for m in got if m.arbitration_id == 0x10]) == 3


def test_up_to_15_lost_frames_keep_the_sync() -> None:
    sig, ver, codec, _ = pair()
    sent = [m for f in act(codec, 40) for m in sig.outgoing(f)]
    acts = [m for m in sent if m.arbitration_id == 0x10]
    kept = [sent[0], *acts[:3], *acts[18:]]  # 15 lost in a row
    got, why = deliver(ver, kept)
    assert why == [] and len(got) == len(kept)


def test_tagged_frames_wait_for_their_tag() -> None:
    sig, ver, codec, _ = pair()
    posts = [FastEncoder(codec, n).encode({"ReplySeq": 1, "Disp": 0.0, "Vel": 0.1})
             for n in ("POST_FL", "POST_FR", "POST_RL", "POST_RR")]
    out = [m for p in posts for m in sig.outgoing(p)]
    assert [m.arbitration_id for m in out] == [0x24, 32, 33, 34, 35, 0x24]  # sync, 4, tag
    for m in out[:-1]:
        assert ver.accept(m) == (([m], None) if m.arbitration_id == 0x24 else ([], None))
    got, why = ver.accept(out[-1])
    assert why is None and [m.arbitration_id for m in got] == [32, 33, 34, 35, 0x24]
    # a forged POST in front of the next group: not covered by the tag, refused
    forged = FastEncoder(Codec(node="CONTROLLER"), "POST_FL").encode(
        {"ReplySeq": 2, "Disp": 0.0, "Vel": 2.0})
    assert ver.accept(forged) == ([], None)  # held
    two = [m for p in posts[:2] for m in sig.outgoing(p)] + sig.flush()  # a group cut short
    for m in two[:-1]:
        ver.accept(m)
    got, why = ver.accept(two[-1])
    assert why == "untagged" and [m.arbitration_id for m in got] == [32, 33, 0x24]
    assert forged not in got


def test_every_commanding_frame_is_in_the_plan() -> None:
    classic = {f.name: f.kind for f in AuthPlan().by_id.values()}
    assert {n for n, k in classic.items() if k == "mac"} == {
        "ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR", "CTRL_Status"}
    assert {n for n, k in classic.items() if k == "tag"} == {
        "POST_FL", "POST_FR", "POST_RL", "POST_RR", "BENCH_Command", "PLANT_Status",
        "IMU_X", "IMU_Y", "IMU_Z"}  # the IMU data drive the controller: a forged one would
    fd = {f.name: (f.kind, f.mac_len) for f in AuthPlan(True).by_id.values()}
    assert fd["CTRL_FD"] == ("mac", 8) and fd["PLANT_FD"] == ("mac", 8)


def test_fd_frames_carry_a_64_bit_mac() -> None:
    sig, ver, codec, _ = pair(node="PLANT", to="CONTROLLER", fd=True)
    sample = {s: 0.0 for s in ("Seq", "AccelX", "AccelY", "AccelZ", "RollRate", "PitchRate",
                               "YawRate", "Mode", "FaultFlags", "DeadlineMisses", "Tick",
                               "SimTime")}
    sent = [m for f in frames(codec, "PLANT_FD", 3, **sample) for m in sig.outgoing(f)]
    got, why = deliver(ver, sent)
    assert why == [] and len(got) == 4
    bad = bytearray(sent[-1].data)
    bad[60] ^= 1
    from bridge import e2e
    bad[0] = e2e.e2e_crc(bad, e2e.data_id_state(4124))
    msg = can.Message(arbitration_id=28, data=bad, is_fd=True, is_extended_id=False)
    assert ver.accept(msg) == ([], "mac")


def test_key_loading(tmp_path, monkeypatch) -> None:
    assert load_auth_key(None, {}) is None
    key = load_auth_key(None, KEY.environ())
    assert key == KEY
    f = tmp_path / "k.hex"
    f.write_text("ab" * 8)
    with pytest.raises(ValueError, match="16 bytes"):
        load_auth_key(f, {})
    f.write_text("zz" * 16)
    with pytest.raises(ValueError, match="not hex"):
        load_auth_key(f, {})
    with pytest.raises(FileNotFoundError, match="no such key file"):
        load_auth_key(tmp_path / "none", {})


def test_a_genuine_sync_replayed_seconds_later_is_stale() -> None:
    sig, _, codec, clock = pair()
    old = [m for f in act(codec, 3) for m in sig.outgoing(f)]
    clock.t += 3.0  # same key, same session: only the time tells
    ver = AuthVerifier(KEY, AuthPlan(), "PLANT", clock)  # it never saw the sender
    got, why = deliver(ver, old)
    assert got == [] and why == ["stale", "unsynced", "unsynced", "unsynced"]


def test_the_hmac_is_hmac_sha256() -> None:
    import hmac as std

    from bridge.authkey import Hmac
    rng = random.Random(5)
    for klen in (16, 32, 64, 65, 100):
        key = rng.randbytes(klen)
        msg = rng.randbytes(rng.randrange(0, 80))
        assert Hmac(key)((msg[:3], msg[3:]), 32) == std.digest(key, msg, "sha256")


def test_a_receiver_that_joins_in_mid_epoch_finds_the_counts() -> None:
    sig, _, codec, clock = pair()
    deliver(AuthVerifier(KEY, AuthPlan(), "PLANT", clock),
            [m for f in act(codec, 300) for m in sig.outgoing(f)])  # 300 counts into the epoch
    clock.t += 0.15  # the next frame brings a repeat sync (Covered 1)
    late = AuthVerifier(KEY, AuthPlan(), "PLANT", clock)
    sent = [m for f in act(codec, 5) for m in sig.outgoing(f)]
    assert sent[0].arbitration_id == 0x24 and sent[0].data[1] >> 5 == 1
    got, why = deliver(late, sent)
    assert why == [] and len(got) == len(sent)
    # while joining, a frame that matches no count is not counted as forged
    late2 = AuthVerifier(KEY, AuthPlan(), "PLANT", clock)
    clock.t += 0.15
    sync, *acts = [m for f in act(codec, 2) for m in sig.outgoing(f)]
    late2.accept(sync)
    bad = bytearray(acts[0].data)
    bad[5] ^= 1
    from bridge import e2e
    bad[0] = e2e.e2e_crc(bad, e2e.data_id_state(4112))
    forged = can.Message(arbitration_id=0x10, data=bad, is_extended_id=False)
    assert late2.accept(forged) == ([], "unsynced") and late2.forged() == 0
    assert late2.accept(acts[0]) == ([acts[0]], None)
    # once found, the count is exact again: a replay of it is refused as forged
    assert late2.accept(acts[0]) == ([], "mac")


def test_a_late_joiner_takes_the_tags_of_the_epoch_it_joined() -> None:
    sig, _, codec, clock = pair(node="RIG", to="CONTROLLER")
    enc = FastEncoder(codec, "BENCH_Command")
    cmd = dict.fromkeys(("Command", "RoadId", "Speed", "Duration", "Seed", "ControllerMode"), 0)
    for _ in range(40):  # 40 commands (each a tag) into the epoch
        sig.outgoing(enc.encode(cmd))
        clock.t += 0.01
    late = AuthVerifier(KEY, AuthPlan(), "CONTROLLER", clock)
    clock.t += 0.1
    got, why = deliver(late, sig.outgoing(enc.encode(cmd)))
    assert why == [] and [m.arbitration_id for m in got] == [0x31, 0x30, 0x31]


def test_the_first_sync_of_an_epoch_restarts_the_counts_exactly() -> None:
    sig, ver, codec, clock = pair()
    deliver(ver, [m for f in act(codec, 3) for m in sig.outgoing(f)])
    clock.t += 1.0
    sent = [m for f in act(codec, 1) for m in sig.outgoing(f)]
    assert sent[0].data[1] >> 5 == 0  # Covered 0: the epoch's first sync
    deliver(ver, sent)
    assert not ver.joining


def imu(codec: Codec, seq: int, accel: float = 0.1) -> list[can.Message]:
    return [FastEncoder(codec, n).encode({"Seq": seq, a: accel, r: 0.01})
            for n, a, r in (("IMU_X", "AccelX", "RollRate"), ("IMU_Y", "AccelY", "PitchRate"),
                            ("IMU_Z", "AccelZ", "YawRate"))]


def test_an_imu_sample_is_one_tagged_group_and_a_forged_frame_in_it_is_left_out() -> None:
    sig, ver, codec, _ = pair(node="PLANT", to="CONTROLLER")
    sent = [m for f in imu(codec, 7) for m in sig.outgoing(f)]
    assert [m.arbitration_id for m in sent] == [0x102, 0x18, 0x19, 0x1A, 0x102]  # sync, 3, tag
    got, why = deliver(ver, sent)
    assert why == [] and [m.arbitration_id for m in got] == [0x102, 0x18, 0x19, 0x1A, 0x102]
    # a rogue's IMU_Z (E2E right, 150 m/s^2) between the genuine Y and Z of the next sample
    forged = FastEncoder(Codec(node="PLANT"), "IMU_Z").encode(
        {"Seq": 8, "AccelZ": 150.0, "YawRate": 0.0})
    x, y, z, tag = [m for f in imu(codec, 8) for m in sig.outgoing(f)]
    got, why = deliver(ver, [x, y, forged, z, tag])
    assert why == ["untagged"] and got == [x, y, z, tag] and forged not in got
    # the forged frame alone, with no tag of its own, is never handed on
    held, why = deliver(ver, [forged])
    assert held == [] and why == []


def test_a_node_that_gets_only_some_groups_keeps_the_count() -> None:
    """The rig hears every AUTH_PLANT frame but not the IMU frames its tags cover: the status
    tags must still verify however many IMU tags came between."""
    sig, _, codec, clock = pair(node="PLANT", to="RIG")
    rig = AuthVerifier(KEY, AuthPlan(), "RIG", clock)
    status = FastEncoder(codec, "PLANT_Status")
    seen = []
    for k in range(120):
        frames = imu(codec, k % 256)
        if k % 50 == 0:
            frames.insert(0, status.encode({"Mode": 1, "FaultFlags": 0, "DeadlineMisses": 0,
                                            "Tick": k, "SimTime": k * 0.002}))
        for m in (m for f in frames for m in sig.outgoing(f)):
            if m.arbitration_id in (0x100, 0x102):  # the rig's filter: status and AUTH_PLANT
                out, why = rig.accept(m)
                seen += [(x.arbitration_id, why) for x in out]
        clock.t += 0.002
    statuses = [fid for fid, _ in seen if fid == 0x100]
    assert len(statuses) == 3 and rig.counts["mac"] == 0


def test_a_group_that_spans_a_new_second_keeps_its_tag() -> None:
    sig, ver, codec, clock = pair(node="PLANT", to="CONTROLLER")
    clock.t = EPOCH0 + 1000.9999
    deliver(ver, [m for f in imu(codec, 1) for m in sig.outgoing(f)])
    x, y, z = imu(codec, 2)
    out = sig.outgoing(x)
    clock.t += 0.0002  # the second turns between IMU_X and IMU_Y
    out += sig.outgoing(y) + sig.outgoing(z)
    assert [m.arbitration_id for m in out] == [0x18, 0x19, 0x1A, 0x102]  # one tag, after Z
    got, why = deliver(ver, out)
    assert why == [] and [m.arbitration_id for m in got] == [0x18, 0x19, 0x1A, 0x102]
    nxt = [m for f in imu(codec, 3) for m in sig.outgoing(f)]
    assert nxt[0].arbitration_id == 0x102 and nxt[0].data[1] >> 5 == 0  # the new epoch's sync
    got, why = deliver(ver, nxt)
    assert why == [] and len(got) == 5
