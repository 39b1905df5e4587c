"""``bench faults`` on a small subset: real figures from two processes on the udp bus.

The baseline, corrupted IMU frames (every corruption caught by the CRC, none used), a rogue
node against authenticated actuator frames (none of its frames accepted, the plant stays
on the legitimate controller), a replay of the controller's own frames seconds later (none
accepted), with 1 s lockstep road tests; a controller restarted mid-test in real time (the
running plant admits the new one, which controls the next test without a fallback); and a
random flood on the actuator and IMU IDs that leaves the control as without it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.realtime  # real-time nodes: run alone (make test)
ROOT = Path(__file__).resolve().parents[2]
PORT = 43500 + os.getpid() % 400 * 4


@pytest.mark.bus
def test_quick_subset_catches_every_corruption_and_rejects_every_forgery(tmp_path: Path) -> None:
    out = tmp_path / "faults"
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "faults", "--quick", "--duration", "1",
         "--cases", "imu-corrupt,rogue-auth,rogue-replay,controller-restarted,flood",
         "--jobs", "1", "--port", str(PORT),
         "--seed", "2", "--out", str(out), "--json", "-"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)
    rows = {r["case"]: r for r in json.loads(proc.stdout)["cases"]}
    assert list(rows) == ["baseline", "imu-corrupt", "rogue-auth", "rogue-replay",
                          "controller-restarted", "flood"], proc.stderr[-2000:]
    assert proc.returncode == (0 if all(r["passed"] for r in rows.values()) else 1)
    assert (out / "faults.json").is_file() and "| imu-corrupt |" in (out / "faults.md").read_text()

    base = rows["baseline"]
    assert base["passed"], base
    assert base["peak_zddot_m"] > 0 and base["reference"]["passive_rms_zddot"] > 0

    corrupt = rows["imu-corrupt"]
    injected = corrupt["injected"]["corrupt"]
    assert injected > 5  # 5 % of ~1,500 IMU frames at least
    assert corrupt["e2e_detections"] == injected  # each one a CRC error: none decoded, none used
    assert corrupt["frames_lost_from_logs"] == {"plant": 0, "controller": 0}
    assert corrupt["stable"] is True and corrupt["passed"], corrupt

    rogue = rows["rogue-auth"]
    assert rogue["rogue_sent"] > 100
    assert rogue["forged_accepted"] == 0
    assert rogue["auth_rejected"] > 100  # verified and rejected (a stopping plant drops some)
    assert rogue["passed"], rogue

    replay = rows["rogue-replay"]  # the passive test's genuine frames, an epoch too old
    assert replay["rogue_sent"] > 100 and replay["forged_accepted"] == 0
    assert replay["auth_rejected"] > 100 and replay["passed"], replay

    restart = rows["controller-restarted"]
    assert restart["restarted_exit"] == 0 and restart["auth_refused"] == 0, restart
    assert restart["after_restart_fallbacks"] == 0 and restart["passed"], restart

    # random frames on the ACT_* and IMU IDs: what passes CRC-8 by luck is refused (the IMU is
    # tagged too), so the active test's RMS is the fault-free one's
    flood = rows["flood"]
    assert flood["flood_rate_hz"] > 100 and flood["rejected_frames"] > 0, flood
    assert flood["checks"]["control_unaffected"] and flood["passed"], flood
