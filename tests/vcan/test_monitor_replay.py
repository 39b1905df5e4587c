"""``bench replay`` and ``bench monitor`` on SocketCAN ``vcan0``, as separate processes.

- A real-world log (tests/fixtures/real-logs/logfile.asc: classic, extended, remote and CAN FD
  frames, plus error frames the replay must skip) is replayed onto vcan0 with ``--fd``; a raw
  socket in this process receives exactly the log's non-error frames, in order.
- A bench log written here (IMU and ACT frames with valid E2E, one frame with a broken CRC,
  three frames with an ID no DBC message has) is replayed while ``bench monitor --once`` listens;
  the monitor's table counts every frame, the unknown IDs and the CRC error.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import can
import pytest
from conftest import OpenBus
from vcan_helpers import drain

from bridge.codec import Codec
from bridge.logs import iter_frames
from tools.runfiles import enlarge_receive_buffer

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[2]
REAL_LOG = ROOT / "tests" / "fixtures" / "real-logs" / "logfile.asc"
BENCH = [sys.executable, "-m", "tools.cli"]
TICKS = 50


def _key(m: can.Message) -> tuple[int, bool, bool, bool, bytes]:
    data = b"" if m.is_remote_frame else bytes(m.data)
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_fd, data)


def test_replay_of_a_real_log_arrives_whole_on_vcan0(open_bus: OpenBus) -> None:
    want = [_key(m) for m in iter_frames(str(REAL_LOG)) if not m.is_error_frame]
    assert len(want) > 10 and any(k[3] for k in want) and any(k[2] for k in want)
    rx = open_bus("vcan0", fd=True)
    enlarge_receive_buffer(rx)
    proc = subprocess.run([*BENCH, "replay", str(REAL_LOG), "-i", "socketcan", "-c", "vcan0",
                           "--fd", "--max-speed"], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:] + proc.stdout[-2000:]
    got = [_key(m) for m in drain(rx, 0.5)]
    assert got == want
    assert re.search(rf"sent {len(want)} frames in .* skipped \d+ error frames", proc.stdout)


def _bench_log(path: Path) -> dict[str, int]:
    """Write a candump log of TICKS bench ticks at 500 Hz; returns what it holds."""
    plant, ctrl = Codec(node="PLANT"), Codec(node="CONTROLLER")
    frames: list[can.Message] = []
    for k in range(TICKS):
        t = 1000.0 + 0.002 * k
        for axis, rate in (("X", "RollRate"), ("Y", "PitchRate"), ("Z", "YawRate")):
            frames.append(plant.encode(f"IMU_{axis}", {"Seq": k % 256, f"Accel{axis}": 0.01 * k,
                                                       rate: 0.0}))
        for corner in ("FL", "FR", "RL", "RR"):
            frames.append(ctrl.encode(f"ACT_{corner}", {"ReplySeq": k % 256, "Force": 10.0 * k,
                                                        "Mode": 1}))
        for m in frames[-7:]:
            m.timestamp = t
        if k == 10:  # a copy of IMU_X with a flipped CRC byte: CRC error, counters untouched
            bad = frames[-7]
            frames.append(can.Message(timestamp=t, arbitration_id=bad.arbitration_id,
                                      data=bytes([bad.data[0] ^ 0xFF]) + bytes(bad.data[1:]),
                                      is_extended_id=False))
        if k in (20, 30, 40):
            frames.append(can.Message(timestamp=t, arbitration_id=0x7FF, data=bytes(8),
                                      is_extended_id=False))
    with can.Logger(str(path)) as log:  # .log: candump format
        for m in frames:
            log.on_message_received(m)
    return {"frames": len(frames), "unknown": 3, "crc_imu_x": 1}


def _row(table: str, name: str) -> list[str]:
    line = next(ln for ln in table.splitlines() if re.match(rf"│\s*{name}\s", ln))
    return [c.strip() for c in line.split("│")[1:-1]]


def test_monitor_counts_a_bench_log_replayed_on_vcan0(open_bus: OpenBus, tmp_path: Path) -> None:
    log = tmp_path / "bench.log"
    expect = _bench_log(log)
    witness = open_bus("vcan0")
    enlarge_receive_buffer(witness)  # it is read only after the replay
    env = {**os.environ, "COLUMNS": "200", "NO_COLOR": "1"}
    mon = subprocess.Popen([*BENCH, "monitor", "-i", "socketcan", "-c", "vcan0", "--once",
                            "--duration", "600"], cwd=ROOT, env=env, text=True,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert mon.stderr is not None
        line = mon.stderr.readline()  # printed once the bus is open
        assert "listening on" in line, line + mon.stderr.read()
        rep = subprocess.run([*BENCH, "replay", str(log), "-i", "socketcan", "-c", "vcan0"],
                             cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert rep.returncode == 0, rep.stderr[-2000:]
        assert f"sent {expect['frames']} frames" in rep.stdout
        assert len(drain(witness, 0.5)) == expect["frames"]  # all on the bus: stop listening
        mon.send_signal(signal.SIGINT)
        out, err = mon.communicate(timeout=120)
    finally:
        if mon.poll() is None:
            mon.kill()
            mon.wait()
    assert mon.returncode == 0, err[-2000:]
    title = re.search(r"frames (\d+)\s+unknown ids (\d+)", out)
    assert title is not None, out
    assert int(title.group(1)) == expect["frames"]
    assert int(title.group(2)) == expect["unknown"]
    cols = ("message", "id", "Hz", "DBC Hz", "values", "crc", "cnt", "lost", "timeout")
    rows = {n: dict(zip(cols, _row(out, n), strict=True)) for n in ("IMU_X", "IMU_Y", "ACT_RR")}
    assert rows["IMU_X"]["crc"] == str(expect["crc_imu_x"])
    assert rows["IMU_Y"]["crc"] == "0" and rows["ACT_RR"]["crc"] == "0"
    assert all(r["cnt"] == "0" and r["lost"] == "0" for r in rows.values())
    assert "AccelY=0.49" in rows["IMU_Y"]["values"]  # the last tick's value, decoded
