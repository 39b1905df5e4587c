"""``--foxglove``: a plant node (``bench sim``) and ``bench monitor`` each serve their topics over
the Foxglove WebSocket protocol on 127.0.0.1; a client connects to both and receives decoded
messages (``/can/decoded/IMU_Z`` signals, ``/can/frames`` records) while the MCAP is written."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from _foxglove_checks import read_mcap, receive_live

from bridge.dbc import load_database

pytestmark = pytest.mark.realtime  # real-time nodes: run alone (make test)
ROOT = Path(__file__).resolve().parents[2]


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [int(s.getsockname()[1]) for s in socks]
    finally:
        for s in socks:
            s.close()


def _bench(*argv: str, log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT,
                            stdout=log.open("wb"), stderr=subprocess.STDOUT)


@pytest.mark.bus
def test_sim_and_monitor_serve_decoded_topics_live(tmp_path: Path) -> None:
    sim_port, mon_port = _free_ports(2)
    # the default bus of both (bench monitor has no --port)
    sim = _bench("sim", "--mcap", str(tmp_path / "plant.mcap"), "--mcap-decoded",
                 "--foxglove", str(sim_port), log=tmp_path / "sim.log")
    mon = _bench("monitor", "--foxglove", str(mon_port), "--duration", "60",
                 log=tmp_path / "mon.log")
    want = {"/can/frames", "/can/decoded/IMU_Z"}
    try:
        from_sim = receive_live(sim_port, want, need=20, timeout=30.0)
        from_mon = receive_live(mon_port, want, need=20, timeout=30.0)
    except OSError as exc:
        raise AssertionError(f"{exc}: {(tmp_path / 'sim.log').read_text()[-1500:]} "
                             f"{(tmp_path / 'mon.log').read_text()[:500]}") from None
    finally:
        for p in (sim, mon):
            p.send_signal(signal.SIGINT)
        codes = [p.wait(20) for p in (sim, mon)]
    logs = (tmp_path / "sim.log").read_text() + (tmp_path / "mon.log").read_text()
    assert codes == [0, 0], logs
    assert f"ws://127.0.0.1:{sim_port}" in logs and f"ws://127.0.0.1:{mon_port}" in logs
    imu_z = load_database().get_message_by_name("IMU_Z")
    signals = {s.name for s in imu_z.signals}
    for got in (from_sim, from_mon):
        assert len(got["/can/frames"]) >= 20 and len(got["/can/decoded/IMU_Z"]) >= 20, got
        assert all(set(rec) == signals for _, rec in got["/can/decoded/IMU_Z"])
        assert imu_z.frame_id in {rec["id"] for _, rec in got["/can/frames"]}
    # the plant served what it wrote: its live IMU_Z messages are in its file
    file_imu = {json_key(r) for r in read_mcap(tmp_path / "plant.mcap")["topics"][
        "/can/decoded/IMU_Z"][2]}
    assert {json_key(r) for _, r in from_sim["/can/decoded/IMU_Z"]} <= file_imu


def json_key(rec: dict) -> tuple:
    return tuple(sorted(rec.items()))
