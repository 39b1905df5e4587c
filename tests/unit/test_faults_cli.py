"""``--faults`` / ``--auth-key-file`` options of the nodes, ``bench faults`` option errors, the
authenticated bus of a node (tools.nodeguard) and the campaign's figure helpers, on virtual
buses."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can
import pytest

from bridge.authkey import AuthKey
from bridge.codec import Codec
from bridge.faults import FaultEvent, FaultyBus
from tools.cli import main
from tools.faults_campaign import cases
from tools.faults_figures import LogView, commands_after_plant, held_ticks, markdown
from tools.nodeguard import FaultRecorder, GuardHooks, guard_bus

KEY_HEX = "00112233445566778899aabbccddeeff"


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err


@pytest.mark.parametrize("argv, needles", [
    (["faults", "--duration", "0"], ("--duration", "1 .. 120")),
    (["faults", "--duration", "nan"], ("--duration",)),
    (["faults", "--jobs", "9"], ("--jobs", "1 .. 4")),
    (["faults", "--cases", "imu-drop-50%"], ("--cases", "imu-drop-5%", "rogue-auth")),
    (["faults", "--cases", ","], ("--cases",)),
    (["faults", "--model", "/nonexistent/model.npz"], ("model.npz",)),
    (["faults", "--port", "80"], ("--port",)),
    (["sim", "--faults", "drop=2"], ("--faults", "drop", "probability")),
    (["control", "--faults", "lose=0.1"], ("--faults", "unknown key 'lose'")),
    (["run", "--plant-faults", "burst=1s@50ms"], ("--faults", "burst")),
    (["run", "--controller-faults", "delay=3"], ("--faults", "delay", "unit")),
])
def test_bad_options_are_one_line_errors(capsys: pytest.CaptureFixture[str], argv: list[str],
                                         needles: tuple[str, ...]) -> None:
    _one_line_error(capsys, argv, *needles)


def test_key_errors_name_the_source_and_never_echo_the_key(
        capsys: pytest.CaptureFixture[str], tmp_path: Path,
        monkeypatch: pytest.MonkeyPatch) -> None:
    short = tmp_path / "short.key"
    short.write_text("a1b2c3d4e5f6\n")
    err = _one_line_error(capsys, ["sim", "--auth-key-file", str(short)], "16 bytes")
    assert "a1b2c3d4e5f6" not in err
    _one_line_error(capsys, ["sim", "--auth-key-file", str(tmp_path / "none.key")], "none.key")
    monkeypatch.setenv("SUSPENSION_BENCH_AUTH_KEY", "zz" * 16)
    _one_line_error(capsys, ["run", "--roads", ""], "not hex")
    _one_line_error(capsys, ["control", "--no-auth", "--auth-key-file", str(short)],
                    "--no-auth and --auth-key-file")


def test_faults_list_names_every_case_of_the_issue(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["faults", "--list"]) == 0
    names = [ln.split("\t")[0] for ln in capsys.readouterr().out.splitlines()]
    assert names == [c.name for c in cases()]
    for needed in ("baseline", "imu-drop-1%", "imu-drop-5%", "imu-drop-20%", "imu-burst-50ms",
                   "imu-delay-2ticks", "imu-dup", "imu-corrupt", "imu-stale", "imu-wrong-dlc",
                   "unknown-ids", "rogue-e2e", "rogue-auth", "controller-killed",
                   "plant-killed", "bus-gone-controller", "bus-gone-plant", "rogue-replay",
                   "controller-restarted"):
        assert needed in names


def _act(codec: Codec, name: str, seq: int, force: float) -> can.Message:
    return codec.encode(name, {"ReplySeq": seq, "Force": force, "Mode": 1})


class _Node:
    def __init__(self) -> None:
        self.rx_frames = 0
        self.alarms: list[tuple[str, bool, dict[str, Any]]] = []

    def note_intruder(self, kind: str, event: bool, **fields: Any) -> None:
        self.alarms.append((kind, event, fields))


def test_a_guarded_bus_signs_and_refuses_forged_and_unsigned_frames() -> None:
    key = AuthKey(bytes.fromhex(KEY_HEX), b"12345678")
    ctrl, plant = Codec(node="CONTROLLER"), Codec(node="PLANT")
    chan = "faults-cli-guard"
    tx = guard_bus(can.Bus(interface="virtual", channel=chan), ctrl, key)
    rogue = can.Bus(interface="virtual", channel=chan)
    hooks, node = GuardHooks(), _Node()
    hooks.node = node
    rx = guard_bus(can.Bus(interface="virtual", channel=chan), plant, key, hooks)
    try:
        rogue_codec = Codec(node="CONTROLLER")
        for seq in range(50):
            tx.send(_act(ctrl, "ACT_RL", seq, 12.5 * seq))
            rogue.send(_act(rogue_codec, "ACT_RL", seq, 1500.0))  # E2E right, no MAC
        got = []
        while (m := rx.recv(0.05)) is not None:
            got.append(m)
        acts = [plant.decode(m) for m in got if m.arbitration_id == 0x12]
        assert [d.signals["Force"] for d in acts] == [12.5 * s for s in range(50)]
        st = rx.stats()
        assert st["verified"]["mac"] == 50 and node.rx_frames == 50  # refused, still logged
        kinds = [a[0] for a in node.alarms]
        assert kinds.count("auth_reject") == 50 and "second_talker" in kinds
        assert [a[1] for a in node.alarms if a[0] == "auth_reject"].count(True) == 1  # 1 in 100
    finally:
        for b in (tx, rogue, rx):
            b.shutdown()


class _Log:
    def __init__(self) -> None:
        self.events: list[tuple[str, dict]] = []

    def log_event(self, kind: str, **fields: object) -> None:
        self.events.append((kind, fields))


def test_fault_recorder_logs_each_fault_once_the_log_exists() -> None:
    rec = FaultRecorder()
    rec(FaultEvent("drop", "rx", 0.5, 0x18))  # before the log opened: not kept
    log = _Log()
    rec.log = log
    rec(FaultEvent("corrupt", "rx", 1.0, 0x19, "bit 3"))
    assert log.events == [("fault", {"t_bus": 1.0, "fault": "corrupt", "direction": "rx",
                                     "arbitration_id": 0x19, "detail": "bit 3"})]


def test_fail_makes_the_bus_raise_like_an_interface_gone() -> None:
    now = [0.0]
    inner = can.Bus(interface="virtual", channel="faults-cli-fail")
    bus = FaultyBus(inner, "fail=2s", clock=lambda: now[0])
    try:
        bus.send(can.Message(arbitration_id=0x18, data=bytes(8)))
        now[0] = 2.0
        with pytest.raises(can.CanOperationError, match="bus gone"):
            bus.send(can.Message(arbitration_id=0x18, data=bytes(8)))
        with pytest.raises(can.CanOperationError):
            bus.recv(0)
        assert bus.stats["fail"] == 1
    finally:
        bus.shutdown()


def test_held_ticks_and_commands_after_plant() -> None:
    truth = [(k, [100.0] * 4) for k in range(10)] + [(10, [7.0] * 4)] * 3 + [
        (13 + k, [0.0] * 4) for k in range(60)]
    h = held_ticks(truth)
    assert h["held"] == 3 and h["ramp"] == 1 and h["passive_after"] == 60  # a one-tick drop
    ramped = truth[:13] + [(13 + m, [7.0 * (1 - m / 4)] * 4) for m in range(1, 4)] + [
        (16 + k, [0.0] * 4) for k in range(60)]
    h = held_ticks(ramped)  # 7 N held 3 ticks, then 5.25, 3.5, 1.75, 0
    assert (h["held"], h["ramp"], h["passive_after"]) == (3, 4, 60)
    view = LogView(last_imu_rx_ns=10_000_000, act_tx=[(9_000_000, 5.0), (10_100_000, 5.0),
                                                      (14_000_000, 0.0), (16_000_000, 0.0)])
    c = commands_after_plant(view)
    assert c["nonzero_after"] == 1 and c["zero_after"] == 2
    assert c["force_stopped_after_ticks"] == pytest.approx(0.05)


def test_markdown_table_has_a_row_per_case() -> None:
    row = {"case": "imu-corrupt", "rate": "5 %", "frames_affected": 3, "e2e_detections": 3,
           "safe_state_entries": 0, "peak_zddot_m": 0.6, "peak_zddot_vs_fault_free": 1.0,
           "peak_mu": 0.3, "peak_mu_vs_fault_free": 1.0, "stable": True,
           "frames_lost_from_logs": {"plant": 0, "controller": 0}, "passed": True}
    table = markdown([row, {**row, "case": "x", "passed": False, "peak_zddot_m": None}])
    lines = table.splitlines()
    assert len(lines) == 4 and "| imu-corrupt | 5 % | 3 | 3 | 0 | 0.6 (1.00x)" in lines[2]
    assert lines[3].endswith("| **no** |")
