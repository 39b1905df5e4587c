"""The two-process bench with the CAN FD frame profile on SocketCAN ``vcan0`` (``bench run --fd``).

As tests/vcan/test_bench_vcan.py (100 Hz, lockstep with a 2 s answer wait for the slow UML
guest, bumpy road) but with ``--fd`` and no campaign: the controller starts from the model the
classic run's campaign identified (``--model``; the FD campaign is covered over udp by
tests/integration/test_bench_fd.py). vcan0 carries 64-byte FD frames (its MTU is CANFD_MTU), the
nodes send one ``PLANT_FD`` / ``CTRL_FD`` a tick and their kernel filters pass the FD IDs.
Select it with ``-k fd`` (the classic run still runs first, for its model).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from vcan_helpers import VcanRun

from bridge.logs import iter_frames
from bridge.protocol import ACT, IMU, POST, FrameId

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[2]
CLASSIC_IDS = {FrameId[n] for n in (*ACT, *IMU, *POST, "PLANT_Status")}


@pytest.mark.timeout(900)  # minutes inside UML on a loaded 2-core host
def test_bench_run_fd_profile_on_vcan0(tmp_path: Path, vcan_run: VcanRun) -> None:
    model = vcan_run.out / "model.npz"
    assert model.is_file(), f"the classic vcan run left no model: {vcan_run.proc.stderr[-2000:]}"
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", "-i", "socketcan", "-c", "vcan0", "--fd",
         "--rate", "100", "--clock", "lockstep", "--lockstep-timeout", "2",
         "--model", str(model), "--roads", "bumpy", "--no-realtime", "--start-timeout",
         "300", "--out", str(out), "--json", "-"],
        cwd=ROOT, capture_output=True, text=True, timeout=800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads(proc.stdout)
    assert "socketcan" in s["bus"]["interface"].lower()
    assert s["campaign_s"] == 0.0  # no campaign: the saved model
    bumpy = s["roads"]["bumpy"]
    assert bumpy["active"]["rms_zddot_m"] < 0.6 * bumpy["passive"]["rms_zddot_m"]
    plant, ctrl = s["frames"]["plant"], s["frames"]["controller"]
    assert set(plant["sent"]) == {"PLANT_FD", "PLANT_Result"}
    assert set(ctrl["sent"]) == {"CTRL_FD", "CTRL_Status"}
    for frames in (plant, ctrl):
        assert set(frames["e2e_errors"].values()) == {0} and frames["lost"] == {}
    # kernel filters: the FD frame, the rig's command and the authenticated plane's tag frames
    assert set(ctrl["received"]) == {"PLANT_FD", "BENCH_Command", "AUTH_PLANT", "AUTH_RIG"}
    ids = set()
    for msg in iter_frames(out / "plant.mcap"):
        ids.add(msg.arbitration_id)
        if msg.arbitration_id in (0x14, 0x1C):
            assert msg.is_fd and len(msg.data) == 64
    assert {FrameId.CTRL_FD, FrameId.PLANT_FD} <= ids and not ids & CLASSIC_IDS
