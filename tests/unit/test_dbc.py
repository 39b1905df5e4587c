"""The DBC is complete and consistent with the bench's requirements."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from cantools.database.can import Signal

from bridge import dbc

NODES = {"PLANT", "CONTROLLER", "RIG"}


def all_specs() -> list[dbc.MessageSpec]:
    return [dbc.spec_of(m) for m in dbc.load_database().messages]


def test_every_message_has_sender_cycle_time_comment_and_e2e() -> None:
    db = dbc.load_database()
    assert {n.name for n in db.nodes} == NODES
    for m in db.messages:
        assert m.senders and set(m.senders) <= NODES, m.name
        assert m.dbc is not None and "GenMsgCycleTime" in m.dbc.attributes, m.name
        assert m.comment, m.name
        assert m.get_signal_by_name("CRC").length == 8
        assert m.get_signal_by_name("Counter").length == 4
        assert not m.is_extended_frame and m.frame_id < 0x800


def test_data_ids_and_frame_ids_are_unique() -> None:
    specs = all_specs()
    assert len({s.data_id for s in specs}) == len(specs)
    assert len({s.frame_id for s in specs}) == len(specs)


def test_safety_frames_have_the_highest_priority() -> None:
    specs = {s.name: s for s in all_specs()}
    fast = [s for s in specs.values()
            if s.name.startswith(("ACT_", "IMU_", "CTRL_FD", "PLANT_FD", "LOOKAHEAD"))]
    others = [s for s in specs.values() if s not in fast]
    assert max(s.frame_id for s in fast) < min(s.frame_id for s in others)


def test_profiles() -> None:
    classic = dbc.load_specs(fd=False)
    fd = dbc.load_specs(fd=True)
    assert {"IMU_X", "IMU_Y", "IMU_Z", "ACT_FL", "POST_RR", "PLANT_Status"} <= set(classic)
    assert "PLANT_FD" not in classic and "IMU_X" not in fd
    assert {"PLANT_FD", "CTRL_FD", "CTRL_Status", "BENCH_Command", "PLANT_Result", "AUTH_CTRL",
            "AUTH_RIG", "AUTH_PLANT", "LOOKAHEAD"} == set(fd)
    assert all(s.length == 8 and not s.is_fd for s in classic.values())
    assert fd["PLANT_FD"].length == 64 and fd["PLANT_FD"].is_fd


def _sig(msg: str, sig: str) -> Signal:
    return dbc.message_by_name(msg).get_signal_by_name(sig)


def _lim(s: Signal) -> tuple[float, float, float]:
    """(minimum, maximum, scale) of a signal that has limits."""
    assert s.minimum is not None and s.maximum is not None
    return float(s.minimum), float(s.maximum), float(s.scale)


@pytest.mark.parametrize("msg", ["IMU_X", "PLANT_FD"])
def test_imu_resolution_beats_noise(msg: str) -> None:
    accel_noise, paper_gyro_noise = 0.0093, 7.1e-5
    for name in ("AccelX", "AccelY", "AccelZ", "RollRate", "PitchRate", "YawRate"):
        try:
            s = _sig(msg, name)
        except KeyError:
            continue
        lo, hi, scale = _lim(s)
        q = scale / math.sqrt(12)
        if name.startswith("Accel"):
            assert hi >= 16 * 9.80665 and lo <= -16 * 9.80665
            assert q < accel_noise / 5
        else:
            assert hi >= math.radians(300) and lo <= -math.radians(300)
            assert scale <= 6e-5 and q < paper_gyro_noise / 5


def test_actuator_and_post_scaling() -> None:
    lo, hi, scale = _lim(_sig("ACT_FL", "Force"))
    assert scale <= 1.0 and lo <= -5000 and hi >= 5000
    lo, hi, scale = _lim(_sig("POST_FL", "Disp"))
    assert scale <= 1e-5 + 1e-12 and hi >= 0.2 and lo <= -0.2
    lo, hi, _ = _lim(_sig("POST_FL", "Vel"))
    assert hi >= 2 and lo <= -2
    assert _sig("IMU_X", "Seq").length == 8 and _sig("ACT_RR", "ReplySeq").length == 8


def test_post_frames_have_two_senders() -> None:
    assert set(dbc.message_by_name("POST_FL").senders) == {"CONTROLLER", "RIG"}


def test_lookup_errors_are_clear(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"unknown CAN message 'NOPE'"):
        dbc.message_by_name("NOPE")
    assert dbc.message_by_id(0x7FF) is None
    with pytest.raises(FileNotFoundError, match=r"missing\.dbc"):
        dbc.load_database(tmp_path / "missing.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc")
    with pytest.raises(ValueError, match="could not be parsed"):
        dbc.load_database(bad)
