"""The whole bench with the CAN FD frame profile (``bench run --fd``) in lockstep on the udp bus.

Two node processes (plant, controller) exchange one ``PLANT_FD`` and one ``CTRL_FD`` a tick; the
campaign identifies the model and the closed loop beats passive on the bumpy road. Both nodes'
MCAP files show only FD-profile frames (no ``IMU_*``, ``ACT_*``, ``POST_*``, ``PLANT_Status``).
The signal scales of both profiles are the same, so the road-test metrics equal those of the
session's classic lockstep run (``lockstep_run`` in conftest.py: same seed and campaign).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from _lockstep import LockstepRun, lockstep_bench_run

from bridge.logs import iter_frames
from bridge.protocol import ACT, IMU, POST, FrameId

ROOT = Path(__file__).resolve().parents[2]
FD_IDS = {FrameId.CTRL_FD, FrameId.PLANT_FD}
# frames of both profiles; the AUTH_* frames carry the signed syncs and the tags of the frames
# without room for a MAC
BOTH_IDS = {FrameId[n] for n in ("BENCH_Command", "CTRL_Status", "PLANT_Result", "AUTH_CTRL",
                                 "AUTH_RIG", "AUTH_PLANT")}
CLASSIC_IDS = {FrameId[n] for n in (*ACT, *IMU, *POST, "PLANT_Status")}


@pytest.fixture(scope="module")
def fd_run(tmp_path_factory: pytest.TempPathFactory) -> LockstepRun:
    return lockstep_bench_run(tmp_path_factory.mktemp("fd") / "run",
                              44600 + os.getpid() % 400, "--fd")


@pytest.mark.bus
def test_bench_run_fd_profile_lockstep(fd_run: LockstepRun) -> None:
    s, out = fd_run.summary, fd_run.folder
    assert s["error"] is None and s["exit_codes"] == {"plant": 0, "controller": 0}
    assert min(s["identification"]["fit_percent"]) > 95.0
    bumpy = s["roads"]["bumpy"]
    assert bumpy["active"]["rms_zddot_m"] < 0.5 * bumpy["passive"]["rms_zddot_m"]

    plant, ctrl = s["frames"]["plant"], s["frames"]["controller"]
    assert set(plant["sent"]) == {"PLANT_FD", "PLANT_Result"}
    assert set(ctrl["sent"]) == {"CTRL_FD", "CTRL_Status"}
    assert plant["received"]["CTRL_FD"] > 0.9 * plant["sent"]["PLANT_FD"]
    assert sum(plant["e2e_errors"].values()) == 0 and sum(ctrl["e2e_errors"].values()) == 0
    for node in ("plant", "controller"):
        ids: Counter[int] = Counter()
        for msg in iter_frames(out / f"{node}.mcap"):
            ids[msg.arbitration_id] += 1
            if msg.arbitration_id in FD_IDS:
                assert msg.is_fd and len(msg.data) == 64, msg
        assert not set(ids) & CLASSIC_IDS, (node, ids)
        assert set(FD_IDS) <= set(ids) and set(ids) <= set(FD_IDS) | BOTH_IDS, (node, ids)


@pytest.mark.bus
def test_fd_profile_gives_the_classic_metrics(fd_run: LockstepRun,
                                              lockstep_run: LockstepRun) -> None:
    for run in (fd_run, lockstep_run):  # equal only if no tick went on without its answer
        by_mode = run.summary["deadline_misses"]["lockstep_timeouts_by_mode"] or {}
        late = {m: n for m, n in by_mode.items() if m != "idle"}
        if late:  # a node starved > 1 s (host load): the run is not deterministic
            pytest.skip(f"{run.folder.parent.name}: lockstep ticks without their answer {late}")
    fd, classic = fd_run.summary["roads"]["bumpy"], lockstep_run.summary["roads"]["bumpy"]
    assert fd_run.summary["campaign_s"] == lockstep_run.summary["campaign_s"]
    for mode in ("passive", "active"):
        for k, v in classic[mode].items():
            if k == "integrity":  # the run's timing record, not a metric
                continue
            assert fd[mode][k] == pytest.approx(v, rel=1e-9, abs=1e-12), (mode, k)


@pytest.mark.bus
def test_identify_from_an_fd_log_reproduces_the_live_model(fd_run: LockstepRun,
                                                            tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "identify", str(fd_run.folder / "controller.mcap"),
         "--out", str(tmp_path / "m.npz"), "--compare", str(fd_run.folder / "model.npz"),
         "--json", "-"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout)["compare"]["max_abs_diff"] == 0.0
