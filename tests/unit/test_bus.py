"""Opening buses: defaults, python-can configuration, one-line errors, self-echo filtering."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import can
import pytest
from can.interfaces.virtual import VirtualBus

from bridge import bus as bbus
from bridge.bus import NodeBus, open_bus
from bridge.bus_args import add_bus_arguments, bus_from_args
from bridge.codec import Codec
from bridge.errors import BridgeError, BusOpenError


@pytest.fixture(autouse=True)
def _no_can_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Tests see no CAN_* variables and no python-can config file of the developer."""
    for var in list(os.environ):
        if var.startswith("CAN_"):
            monkeypatch.delenv(var)
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "none.conf")])


def test_unknown_interface_is_one_clear_line() -> None:
    with pytest.raises(BusOpenError) as info:
        open_bus("no_such_iface", "x")
    text = str(info.value)
    assert "\n" not in text and "no_such_iface" in text and "fix:" in text and "socketcan" in text
    assert isinstance(info.value, BridgeError)


def test_missing_socketcan_device_says_how_to_fix() -> None:
    with pytest.raises(BusOpenError) as info:
        open_bus("socketcan", "nosuchcan0")
    text = str(info.value)
    assert "nosuchcan0" in text and "socketcan" in text
    if "family" in text:
        assert "udp_multicast" in text  # kernel without SocketCAN (like CI here)
    else:
        assert "modprobe vcan" in text or "ip link" in text


@pytest.mark.parametrize(
    ("exc", "hint"),
    [
        (OSError(19, "No such device"), "scripts/hostlocal"),
        (can.CanInterfaceNotImplementedError("msgpack is not installed"), "python-can[multicast]"),
    ],
)
def test_udp_multicast_errors_say_how_to_fix(
    monkeypatch: pytest.MonkeyPatch, exc: Exception, hint: str
) -> None:
    def refuse(**kwargs: object) -> can.BusABC:
        raise exc

    monkeypatch.setattr(can, "Bus", refuse)
    with pytest.raises(BusOpenError) as info:
        open_bus("udp_multicast")
    text = str(info.value)
    assert hint in text and bbus.UDP_GROUP_IPV4 in text and "\n" not in text


def test_socketcan_no_such_device_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(**kwargs: object) -> can.BusABC:
        raise OSError(19, "No such device")

    monkeypatch.setattr(can, "Bus", refuse)
    with pytest.raises(BusOpenError, match="sudo modprobe vcan"):
        open_bus("socketcan", "vcan0")


def test_defaults_prefer_vcan0(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(bbus, "VCAN_SYSFS", tmp_path)
    assert bbus.default_interface() == ("socketcan", "vcan0")
    monkeypatch.setattr(bbus, "VCAN_SYSFS", tmp_path / "absent")
    assert bbus.default_interface() == ("udp_multicast", "239.74.163.2")


def test_default_udp_multicast_gets_hop_limit_zero(monkeypatch: pytest.MonkeyPatch) -> None:
    """No bus is opened: can.Bus is replaced by a recorder returning a virtual bus."""
    seen: dict[str, object] = {}
    real_bus = can.Bus

    def record(**kwargs: object) -> can.BusABC:
        seen.update(kwargs)
        return real_bus(interface="virtual", channel="rec")

    monkeypatch.setattr(bbus, "VCAN_SYSFS", Path("/nonexistent/vcan0"))
    monkeypatch.setattr(can, "Bus", record)
    open_bus().shutdown()
    assert seen["interface"] == "udp_multicast" and seen["channel"] == "239.74.163.2"
    assert seen["hop_limit"] == 0 and seen["fd"] is False


def test_environment_variables_are_honoured(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from_env")
    with open_bus() as b:
        assert isinstance(b, VirtualBus)
        assert b.channel_info.endswith("from_env") or "from_env" in str(b.channel_info)


def test_argparse_helpers() -> None:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    args = parser.parse_args(["-i", "virtual", "-c", "argchan", "-b", "500000", "--fd"])
    assert (args.interface, args.channel, args.bitrate, args.fd) == (
        "virtual",
        "argchan",
        500000,
        True,
    )
    with bus_from_args(args) as b:
        assert isinstance(b, VirtualBus)


def test_node_bus_drops_own_frames_on_an_echoing_bus() -> None:
    raw_a = can.Bus(interface="virtual", channel="echo", receive_own_messages=True)
    raw_b = can.Bus(interface="virtual", channel="echo", receive_own_messages=True)
    ctrl, rig = Codec(node="CONTROLLER"), Codec(node="RIG")
    a, b = NodeBus.for_node(raw_a, ctrl, echoes=True), NodeBus.for_node(raw_b, rig, echoes=True)
    try:
        a.send(ctrl.encode("ACT_FL", {"Force": 10, "Mode": 1, "ReplySeq": 1}))  # own ID
        a.send(ctrl.encode("POST_FL", {"Disp": 0.01, "Vel": 0, "ReplySeq": 1}))  # shared ID
        b.send(
            rig.encode("POST_FL", {"Disp": 0.02, "Vel": 0, "ReplySeq": 1})
        )  # same ID, other node
        got_a = [m for m in iter(lambda: a.recv(0.05), None)]
        got_b = [m for m in iter(lambda: b.recv(0.05), None)]
        assert [Codec().decode(m).signals["Disp"] for m in got_a] == [pytest.approx(0.02)]
        assert sorted(Codec().decode(m).name or "" for m in got_b) == ["ACT_FL", "POST_FL"]
        assert a.dropped_own == 2 and b.dropped_own == 1
    finally:
        a.shutdown()
        b.shutdown()


def test_node_bus_timeout_is_kept() -> None:
    with NodeBus(can.Bus(interface="virtual", channel="quiet")) as nb:
        t0 = time.monotonic()
        assert nb.recv(0.05) is None
        assert 0.04 <= time.monotonic() - t0 < 30.0  # waited; the upper bound only catches a hang


@pytest.mark.bus
def test_udp_multicast_default_bus_and_echo_filter() -> None:
    from can.interfaces.udp_multicast import UdpMulticastBus

    a_raw = open_bus("udp_multicast", port=43199)
    b_raw = open_bus("udp_multicast", port=43199)
    assert isinstance(a_raw, UdpMulticastBus) and a_raw._multicast.hop_limit == 0
    plant, ctrl = Codec(node="PLANT"), Codec(node="CONTROLLER")
    a, b = NodeBus.for_node(a_raw, plant), NodeBus.for_node(b_raw, ctrl)
    try:
        assert a.echoes and b.echoes
        a.send(plant.encode("IMU_X", {"Seq": 1, "AccelX": 0.5, "RollRate": 0}))
        got = b.recv(1.0)
        assert got is not None and ctrl.decode(got).verdict.name == "OK"
        b.send(ctrl.encode("POST_FL", {"Disp": 0.0, "Vel": 0.0, "ReplySeq": 1}))
        assert a.recv(1.0) is not None  # PLANT hears the post command
        assert a.recv(0.2) is None and b.recv(0.2) is None  # echoes dropped
        assert a.dropped_own == 1 and b.dropped_own == 1
    finally:
        a.shutdown()
        b.shutdown()


# ---------------------------------------------------------------- bus load and monitor


def test_crc15_and_stuffing_rules() -> None:
    from bridge.busload import crc15, stuff_positions

    bits = [int(b) for byte in b"123456789" for b in f"{byte:08b}"]
    assert crc15(bits) == 0x059E  # CRC-15/CAN check value
    assert stuff_positions([0] * 5) == [4]
    assert stuff_positions([0] * 10) == [4, 9]
    assert stuff_positions([0, 0, 0, 0, 0, 1, 1, 1, 1]) == [4, 8]  # stuff bit starts the next run
    assert stuff_positions([0, 1] * 20) == []


def test_frame_bits_are_between_the_bounds() -> None:
    from bridge.busload import frame_bits, worst_case_classic_bits

    codec = Codec()
    for i, name in enumerate(codec.message_names(periodic=True)):
        values = {s: 0.0 for s in codec.spec(name).signal_names}
        msg = codec.encode(name, values)
        bits = frame_bits(msg).nominal
        assert 47 + 64 <= bits <= worst_case_classic_bits(8), (name, i)
    alternating = can.Message(arbitration_id=0x555, is_extended_id=False, data=b"\x55" * 8)
    assert (
        frame_bits(alternating).nominal
        < frame_bits(can.Message(arbitration_id=0x000, is_extended_id=False, data=bytes(8))).nominal
    )
    fd = Codec(fd=True).encode(
        "PLANT_FD", dict.fromkeys(Codec(fd=True).spec("PLANT_FD").signal_names, 0)
    )
    fb = frame_bits(fd)
    assert fd.is_fd and fd.bitrate_switch and 29 <= fb.nominal <= 40 and 512 + 30 < fb.data < 700
    assert fb.time_s(1e6, 4e6) < fb.time_s(1e6, 1e6)


def test_monitor_state_and_table_without_a_bus() -> None:
    from rich.console import Console

    from tools.cmd_monitor import MonitorState, build_table

    tx = Codec(node="PLANT")
    state = MonitorState(Codec(), bitrate=1_000_000, window_s=1.0)
    t0 = 5000.0
    state.codec.start(t0)
    for i in range(500):
        m = tx.encode("IMU_X", {"Seq": i % 256, "AccelX": 1.5, "RollRate": 0.25})
        m.timestamp = t0 + i * 0.002
        if i == 100:
            m.data[3] ^= 1  # one CRC error
        if i == 200:
            continue  # one frame lost
        state.feed(m)
    now = t0 + 1.0
    rows = {r["name"]: r for r in state.rows(now)}
    imu = rows["IMU_X"]
    assert imu["rate_hz"] == pytest.approx(498, abs=2)
    assert imu["crc_errors"] == 1 and imu["lost"] == 2 and imu["counter_errors"] == 2
    assert imu["values"] == {"Seq": 499 % 256, "AccelX": 1.5, "RollRate": pytest.approx(0.25)}
    assert not imu["timed_out"] and rows["IMU_Y"]["frames"] == 0
    assert 0.05 < state.load(now) < 0.07  # ~500 frames of ~120 bits at 1 Mbit/s
    assert rows["IMU_X"]["timed_out"] is False
    later = {r["name"]: r for r in state.rows(now + 0.1)}
    assert later["IMU_X"]["timed_out"] and later["IMU_X"]["timeouts"] == 1
    console = Console(width=200, record=True)
    console.print(build_table(state, now))
    text = console.export_text()
    assert "IMU_X" in text and "AccelX=1.5" in text and "never seen" in text and "bus load" in text


def test_monitor_command_stops_after_duration() -> None:
    from tools.cli import main

    t0 = time.monotonic()
    assert (
        main(["monitor", "-i", "virtual", "-c", "monitor_test", "--once", "--duration", "0.2"]) == 0
    )
    assert time.monotonic() - t0 < 60.0  # it stopped by itself (a hang guard, not a speed test)
    assert main(["monitor", "-i", "no_such_iface", "--once"]) == 2
