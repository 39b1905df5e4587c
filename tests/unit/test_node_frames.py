"""The nodes' frame profiles (sim/frames.py, controller/frames.py) through the codec, and the
nodes' safety rules with the CAN FD profile (in process, a list for a bus)."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest

from bridge.bus import node_receive_ids
from bridge.clock import LockstepClock
from bridge.codec import Codec
from bridge.protocol import ACT, IMU, POST, FrameId
from controller.frames import ControllerFrames
from controller.node import ControllerNode, ControllerNodeConfig, PlantGoneError
from controller.session import SessionConfig
from sim.frames import PlantFrames, Status, result_frames
from sim.node import PlantNode, PlantNodeConfig
from sim.vehicle import resolve_vehicle

RNG = np.random.default_rng(7)
Y = np.array([1.234, -2.5, 9.81, 0.3, -0.02, 1.1])  # m/s^2, rad/s
STATUS = Status(mode=3, fault_flags=0x21, deadline_misses=5, tick=1234, sim_time=2.468)


class ListBus:
    """``send`` appends, ``recv`` pops what the test queued."""

    def __init__(self) -> None:
        self.sent: list[can.Message] = []
        self.inbox: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inbox.pop(0) if self.inbox else None


def _codecs(fd: bool) -> tuple[Codec, Codec]:
    return Codec(node="PLANT", fd=fd), Codec(node="CONTROLLER", fd=fd)


@pytest.mark.parametrize("fd", [False, True])
def test_plant_tick_to_controller_sample_round_trip(fd: bool) -> None:
    plant_codec, ctrl_codec = _codecs(fd)
    pf, cf = PlantFrames(fd), ControllerFrames(ctrl_codec)
    frames = pf.tick(77, Y, STATUS)
    assert [n for n, _ in frames] == (["PLANT_FD"] if fd else
                                      ["PLANT_Status", "IMU_X", "IMU_Y", "IMU_Z"])
    got, status = None, None
    for name, sig in frames:
        msg = plant_codec.encode(name, sig, clip=True)
        assert msg.is_fd == fd and len(msg.data) == (64 if fd else 8)
        d = ctrl_codec.decode(msg)
        assert d.valid and d.name == name
        status = cf.status(name, d.signals) or status
        if name in cf.sample_names:
            got = cf.sample(name, d.signals) or got
    assert got is not None and status is not None
    seq, y = got
    assert seq == 77
    np.testing.assert_allclose(y[:3], Y[:3], atol=0.0025 / 2 + 1e-12)
    np.testing.assert_allclose(y[3:], Y[3:], atol=4e-5 / 2 + 1e-12)
    assert (status.mode, status.tick) == (3, 1234)
    assert status.sim_time == pytest.approx(2.468, abs=0.01 if not fd else 1e-3)
    assert not status.new_sequence


def test_classic_sample_needs_all_three_imu_frames() -> None:
    _, ctrl_codec = _codecs(False)
    cf = ControllerFrames(ctrl_codec)
    frames = PlantFrames(False).tick(5, Y, None)
    assert [n for n, _ in frames] == ["IMU_X", "IMU_Y", "IMU_Z"]  # no status when not due
    assert cf.sample(*frames[0]) is None and cf.sample(*frames[2]) is None
    assert cf.sample(*frames[1]) is not None


def test_fd_tick_always_carries_the_status() -> None:
    with pytest.raises(ValueError, match="status"):
        PlantFrames(True).tick(0, Y, None)


@pytest.mark.parametrize("fd", [False, True])
@pytest.mark.parametrize("posts", [False, True])
def test_controller_answer_to_plant_command_round_trip(fd: bool, posts: bool) -> None:
    plant_codec, ctrl_codec = _codecs(fd)
    ref_codec = _codecs(fd)[1]  # cantools' encoding, same counter sequence
    pf, cf = PlantFrames(fd), ControllerFrames(ctrl_codec)
    forces = RNG.uniform(-5000, 5000, 4)
    disp, vel = RNG.uniform(-0.1, 0.1, 4), RNG.uniform(-3, 3, 4)
    answer = cf.answer(200, forces, disp, vel, posts, True)
    names = [n for n, _ in answer]
    if fd:
        assert names == ["CTRL_FD"]
    else:
        assert names == ([f"POST_{c}" for c in ("FL", "FR", "RL", "RR")] if posts else []) + \
            [f"ACT_{c}" for c in ("FL", "FR", "RL", "RR")]
    f_got, v_got = np.full(4, np.nan), np.full(4, np.nan)
    for name, sig in answer:
        msg = cf.enc[name].encode(sig)
        assert msg.is_fd == fd and len(msg.data) == (64 if fd else 8)
        ref = ref_codec.encode(name, sig, clip=True)  # the fast encoder is the codec's
        assert bytes(msg.data) == bytes(ref.data)
        d = plant_codec.decode(msg)
        assert d.valid and name in pf.command_names
        cmd = pf.command(name, d.signals)
        assert cmd is not None and cmd.reply_seq == 200
        f_got[list(cmd.actuators)] = cmd.forces
        v_got[list(cmd.posts)] = cmd.post_vel
    np.testing.assert_allclose(f_got, forces, atol=0.125 + 1e-9)
    if posts:
        np.testing.assert_allclose(v_got, vel, atol=1e-4 + 1e-9)
    elif fd:  # posts not driven: zero in CTRL_FD
        np.testing.assert_array_equal(v_got, 0.0)
    else:  # not sent at all
        assert np.isnan(v_got).all()


def test_receive_filters_follow_the_profile() -> None:
    for fd in (False, True):
        plant_codec, ctrl_codec = _codecs(fd)
        plant_ids, ctrl_ids = node_receive_ids(plant_codec), node_receive_ids(ctrl_codec)
        assert (0x14 in plant_ids) == fd and (0x10 in plant_ids) != fd  # CTRL_FD / ACT_FL
        assert (0x1C in ctrl_ids) == fd and (0x18 in ctrl_ids) != fd  # PLANT_FD / IMU_X
        assert 0x30 in plant_ids and 0x30 in ctrl_ids  # BENCH_Command in both profiles


# -- the nodes with the FD profile ------------------------------------------------------------
def _plant() -> tuple[PlantNode, ListBus, Codec]:
    bus, codec = ListBus(), Codec(node="PLANT", fd=True)
    node = PlantNode(bus, codec, LockstepClock(500.0, 0.1), resolve_vehicle(None),
                     PlantNodeConfig(imu_noise="none"))
    return node, bus, codec


def _ctrl_fd(enc: Codec, seq: int, force: float) -> can.Message:
    sig: dict[str, float] = {"ReplySeq": seq}
    for c in ("FL", "FR", "RL", "RR"):
        sig.update({f"Force_{c}": force, f"Mode_{c}": 1, f"Disp_{c}": 0.0, f"Vel_{c}": 0.0})
    return enc.encode("CTRL_FD", sig)


def test_fd_plant_lockstep_answer_timeout_and_e2e() -> None:
    node, bus, codec = _plant()
    ctrl = Codec(node="CONTROLLER", fd=True)
    node.tick()
    assert [m.arbitration_id for m in bus.sent] == [0x1C]  # one PLANT_FD, no classic frame
    assert not node.ready()
    node._handle(_ctrl_fd(ctrl, 0, 100.0))
    assert node.ready()  # one CTRL_FD answers all four actuators
    np.testing.assert_allclose(node.cmd_force, 100.0)
    bad = _ctrl_fd(ctrl, 0, 100.0)
    bad.data[5] ^= 0x01
    node._handle(bad)
    assert codec.stats.messages["CTRL_FD"].crc_error == 1
    for _ in range(4):  # no valid CTRL_FD for 3+ ticks: passive
        node.tick()
    np.testing.assert_array_equal(node.applied, 0.0)
    last = Codec(node="CONTROLLER", fd=True).decode(bus.sent[-1])
    assert last.name == "PLANT_FD" and last.valid
    flags = int(last.signals["FaultFlags"])
    assert flags & 0x0F == 0x0F and flags & 0x10  # actuator time-outs and the E2E error
    assert node.stats()["frames"]["sent"] == {"PLANT_FD": 5}


def test_fd_controller_answers_each_sample_with_one_ctrl_fd() -> None:
    bus, codec = ListBus(), Codec(node="CONTROLLER", fd=True)
    cfg = ControllerNodeConfig(session=SessionConfig(nominal=resolve_vehicle(None).params),
                               clock="lockstep", campaign_periods=2)
    node = ControllerNode(bus, codec, cfg)
    plant = Codec(node="PLANT", fd=True)
    pf = PlantFrames(True)
    for k in range(3):
        st = Status(mode=3, fault_flags=0, deadline_misses=0, tick=k, sim_time=k * 0.002)
        node._handle(plant.encode(*pf.tick(k, Y, st)[0], clip=True), 0.0)
    assert node.phase == "calibrating"  # Tick 0 at time 0 in campaign mode started the session
    answers = [m for m in bus.sent if m.arbitration_id == 0x14]
    assert len(answers) == 3 and all(m.is_fd and len(m.data) == 64 for m in answers)
    seqs = [int(Codec(node="PLANT", fd=True).decode(m).signals["ReplySeq"]) for m in answers]
    assert seqs == [0, 1, 2]
    classic = {FrameId[n] for n in (*ACT, *IMU, *POST)}
    assert not any(m.arbitration_id in classic for m in bus.sent)
    bad = plant.encode(*pf.tick(3, Y, STATUS)[0], clip=True)
    bad.data[9] ^= 0x80
    node._handle(bad, 0.0)
    assert node.faults & 2 and len([m for m in bus.sent if m.arbitration_id == 0x14]) == 3


@pytest.mark.parametrize("fd", [False, True])
def test_result_frames_round_trip(fd: bool) -> None:
    m = {"peak_zddot_m": 3.7, "rms_zddot_m": 1.49, "peak_thetaddot": 2.3, "rms_thetaddot": 1.07,
         "peak_phiddot": 0.92, "rms_phiddot": 0.40, "peak_mu": [0.33, 0.23, 0.69, 0.78]}
    loads = np.array([700.0, 650.5, 900.25, 880.0])
    plant, rig = Codec(node="PLANT", fd=fd), Codec(node="RIG", fd=fd)
    got: dict[str, float] = {}
    for sig in result_frames(m, loads, 9):
        d = rig.decode(plant.encode("PLANT_Result", sig, clip=True))
        assert d.valid and d.signals["TestId"] == 9
        got.update(d.signals)
    assert got["HeaveAccRms"] == pytest.approx(1.49, abs=1e-4)
    assert got["TyreLoadRms3"] == pytest.approx(900.25, abs=0.05)
    assert got["PeakMu4"] == pytest.approx(0.78, abs=1e-5)


# -- the plant's force path through the node (classic profile, lockstep) -----------------------
def _road_test(mode: int, answer_ticks: int, ticks: int) -> list[list[float]]:
    """A plant node in a road test (ControllerMode ``mode``: 0 passive, 1 active) whose
    controller answers every sample with 1000 N for ``answer_ticks`` ticks, then falls silent;
    the applied forces of each of ``ticks`` ticks."""
    bus, codec = ListBus(), Codec(node="PLANT")
    node = PlantNode(bus, codec, LockstepClock(500.0, 0.1), resolve_vehicle(None),
                     PlantNodeConfig(imu_noise="none"))
    rig, ctrl = Codec(node="RIG"), Codec(node="CONTROLLER")
    node._handle(rig.encode("BENCH_Command", {"Command": 1, "RoadId": 0, "Speed": 10.0,
                                              "Duration": 5.0, "Seed": 0,
                                              "ControllerMode": mode}))
    out = []
    for k in range(ticks):
        node.tick()
        assert node.mode == "road_test" and node.k == k + 1
        out.append(node.applied.tolist())
        if k < answer_ticks:
            for name in ("ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR"):
                node._handle(ctrl.encode(name, {"ReplySeq": k & 0xFF, "Force": 1000.0,
                                                "Mode": 1}))
    return out


def test_the_node_engages_rate_limits_and_ramps_down() -> None:
    f = [row[0] for row in _road_test(1, answer_ticks=20, ticks=50)]
    # ticks 0, 1: not engaged (answers came in 1 tick only); then under the envelope that
    # opens 250 N a tick (5 kN in 20 ticks), inside the 500 N a tick of the rate limit
    assert f[:7] == [0.0, 0.0, 250.0, 500.0, 750.0, 1000.0, 1000.0]
    # answers to samples 0..19; the 3rd tick without one (23) starts the ramp: 50 N a tick
    assert f[20:23] == [1000.0] * 3
    assert f[23:26] == pytest.approx([950.0, 900.0, 850.0])
    assert f[42] == 0.0 and f[41] > 0.0 and all(x == 0.0 for x in f[42:])


def test_a_passive_road_test_applies_zero_whatever_is_commanded() -> None:
    assert all(row == [0.0] * 4 for row in _road_test(0, answer_ticks=30, ticks=30))


def test_the_controller_waits_longer_for_a_plant_to_come_up_than_for_one_to_go() -> None:
    """Before the first IMU frame the silence allowed is ``plant_start_timeout_s`` (a plant
    started beside the controller may import for seconds); after it, ``plant_timeout_s``."""
    bus, codec = ListBus(), Codec(node="CONTROLLER")
    cfg = ControllerNodeConfig(session=SessionConfig(nominal=resolve_vehicle(None).params),
                               clock="lockstep", plant_timeout_s=0.05, plant_start_timeout_s=10.0)
    node = ControllerNode(bus, codec, cfg)
    node._last_imu = time.monotonic() - 1.0  # a second with no plant on the bus
    node._housekeeping()  # not gone: it has not come yet
    plant, pf = Codec(node="PLANT"), PlantFrames(False)
    for m in pf.tick(0, Y, None):
        node._handle(plant.encode(*m, clip=True), 0.0)
    node._last_imu = time.monotonic() - 1.0  # then silent for 1 s
    with pytest.raises(PlantGoneError, match=r"no IMU frame for 0\.05 s: the plant stopped"):
        node._housekeeping()
    late = ControllerNode(ListBus(), codec, ControllerNodeConfig(
        session=cfg.session, clock="lockstep", plant_timeout_s=0.05))
    late._last_imu = time.monotonic() - 1.0  # no start timeout given: plant_timeout_s
    with pytest.raises(PlantGoneError, match=r"for 0\.05 s since the start: no plant"):
        late._housekeeping()
