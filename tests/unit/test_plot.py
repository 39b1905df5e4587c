"""``bench plot``: signals of a log decoded (E2E-checked for the bench's frames) and drawn."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from bridge.codec import Codec
from tools.cli import main
from tools.cmd_plot import collect, parse_signals

N = 200


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A candump log: N ticks of IMU_Z and ACT_FL at 500 Hz, one IMU_Z with a broken CRC,
    one frame of an ID no DBC message has."""
    plant, ctrl = Codec(node="PLANT"), Codec(node="CONTROLLER")
    frames = []
    for k in range(N):
        t = 50.0 + 0.002 * k
        z = plant.encode("IMU_Z", {"Seq": k % 256, "AccelZ": 9.81 + math.sin(0.1 * k),
                                   "YawRate": 0.0})
        a = ctrl.encode("ACT_FL", {"ReplySeq": k % 256, "Force": 10.0 * k,
                                   "Mode": 1 if k >= N // 2 else 0})
        for m in (z, a):
            m.timestamp = t
            frames.append(m)
        if k == 7:
            frames.append(can.Message(timestamp=t, arbitration_id=z.arbitration_id,
                                      data=bytes([z.data[0] ^ 0x5A]) + bytes(z.data[1:]),
                                      is_extended_id=False))
            frames.append(can.Message(timestamp=t, arbitration_id=0x7F0, data=bytes(8),
                                      is_extended_id=False))
    path = tmp_path_factory.mktemp("plot") / "bench.log"
    with can.Logger(str(path)) as out:
        for m in frames:
            out.on_message_received(m)
    return path


def test_signals_are_decoded_checked_and_grouped(log: Path) -> None:
    groups = parse_signals(["AccelZ", "-", "ACT_*.Force", "ACT_FL.Mode:k."])
    data = collect(str(log), str(Path("dbc/suspension.dbc").resolve()), groups)
    first, second = data.subplots
    assert [s.label for s in second] == ["ACT_FL.Force", "ACT_FR.Force", "ACT_RL.Force",
                                         "ACT_RR.Force", "ACT_FL.Mode"]
    force, mode = second[0], second[-1]
    assert not second[1].t  # no ACT_FR frame in the log
    # a bare signal name is every message's signal of that name (IMU_Z and the FD profile's)
    assert len(first) >= 2 and all(s.signal == "AccelZ" for s in first)
    accel = next(s for s in first if s.message == "IMU_Z")
    assert accel.label == "IMU_Z.AccelZ" and accel.unit == "m/s^2"
    assert len(accel.t) == N and data.rejected == 1  # the broken CRC is left out
    assert accel.t[0] == 0.0 and accel.t[-1] == pytest.approx(0.002 * (N - 1))
    assert accel.y[10] == pytest.approx(9.81 + math.sin(1.0), abs=0.01)  # DBC resolution
    assert force.label == "ACT_FL.Force" and force.y[-1] == pytest.approx(10.0 * (N - 1), abs=1)
    assert mode.choices == {0: "passive", 1: "active"} and mode.fmt == "k."
    assert mode.y.count(1.0) == N // 2
    window = collect(str(log), "dbc/suspension.dbc", [[("IMU_Z.AccelZ", "")]], start=0.1,
                     stop=0.2)
    assert min(window.subplots[0][0].t) >= 0.1 and max(window.subplots[0][0].t) <= 0.2


def test_plot_writes_a_png(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "p.png"
    assert main(["plot", str(log), "IMU_Z.AccelZ", "-", "ACT_FL.Force", "ACT_FL.Mode",
                 "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    cap = capsys.readouterr()
    assert f"{3 * N} points of 3 signals" in cap.out
    assert "1 frames left out" in cap.err


def test_a_signal_missing_from_the_log_is_noted(log: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(log), "IMU_Z.AccelZ", "IMU_X.AccelX", "-o",
                 str(tmp_path / "q.svg")]) == 0
    assert "no valid frame of IMU_X.AccelX" in capsys.readouterr().err
    assert main(["plot", str(log), "IMU_X.AccelX", "-o", str(tmp_path / "r.png")]) == 2
    assert "none of its" in capsys.readouterr().err


def test_wildcards_leave_out_the_e2e_signals() -> None:
    from tools.cmd_plot import load_dbc, match_series

    db = load_dbc("dbc/suspension.dbc")
    [wild] = match_series(db, [[("POST_FL.*", "")]])
    assert [s.signal for s in wild] == ["ReplySeq", "Disp", "Vel"]
    [named] = match_series(db, [[("POST_FL.CRC", "")]])
    assert [s.signal for s in named] == ["CRC"]
