"""A result is the controller's, or it says it is not: one real-time ``bench run`` (saved model,
bumpy road) with the plant stopped for 20 ms in the passive test and the controller stopped for
0.3 s in the active test (SIGSTOP, then SIGCONT), asserted by several tests.

The plant's stall makes it run catch-up ticks back to back: overruns, no fallback. The
controller's stall is a silent controller: its last force held at most 3 ticks, then a ramp to
zero in the ramp time (40 ms), the test invalid, and ``bench run`` exits 3 (no
``--allow-invalid``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _ramps import fallback_at, held_by_the_rule, left_late, ramp_ticks
from mcap.reader import make_reader

from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig
from sim.plant import Plant
from sim.truth import FORCE_FIELDS
from sim.vehicle import resolve_vehicle
from tools.offline import run_campaign
from tools.run_integrity import EXIT_INVALID, final_exit_code

pytestmark = pytest.mark.realtime  # real-time nodes: run alone (make test)
ROOT = Path(__file__).resolve().parents[2]
PORT = 45600 + os.getpid() % 300
PLANT_STALL_S, CTRL_STALL_S = 0.02, 0.3
INTO_TEST_S = 1.5  # after the rig's command: the road is built and the test is running
FIELDS = {"ticks", "deadline_misses", "overruns", "late_answers", "missing_answers",
          "fallbacks", "fallback_ticks", "forces_held_ticks", "max_start_jitter_us", "valid"}


@dataclass(frozen=True)
class StallRun:
    folder: Path
    code: int
    summary: dict[str, Any]
    stalled: dict[str, float]  # wall time (time.time) each node was stopped


def _children(pid: int) -> dict[str, int]:
    """``{"plant": pid, "controller": pid}`` of a ``bench run`` process."""
    out: dict[str, int] = {}
    for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
        argv = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
        if b"sim" in argv:
            out["plant"] = int(child)
        elif b"control" in argv:
            out["controller"] = int(child)
    return out


def _stall(pid: int, seconds: float) -> float:
    t = time.time()
    os.kill(pid, signal.SIGSTOP)
    time.sleep(seconds)
    os.kill(pid, signal.SIGCONT)
    return t


@pytest.fixture(scope="module")
def stall_run(tmp_path_factory: pytest.TempPathFactory) -> StallRun:
    base = tmp_path_factory.mktemp("integrity")
    vehicle = resolve_vehicle(None)
    session = ControllerSession(SessionConfig(nominal=vehicle.params),
                                multisine_plan(500.0, n_periods=2))
    run_campaign(session, Plant(vehicle, seed=1))
    model = base / "model.npz"
    session.save_model(model)
    out = base / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "run", "--model", str(model), "--roads", "bumpy",
         "--port", str(PORT), "--out", str(out), "--json", str(base / "summary.json"),
         "--start-timeout", "120"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    stalled: dict[str, float] = {}
    lines = []
    assert proc.stderr is not None
    for line in proc.stderr:  # the rig says when each road test is commanded
        lines.append(line)
        if "road test bumpy" in line:
            time.sleep(INTO_TEST_S)
            nodes = _children(proc.pid)
            if line.strip().endswith("passive"):
                stalled["plant"] = _stall(nodes["plant"], PLANT_STALL_S)
            else:
                stalled["controller"] = _stall(nodes["controller"], CTRL_STALL_S)
    code = proc.wait(300)
    assert set(stalled) == {"plant", "controller"}, "".join(lines[-20:])
    summary = json.loads((base / "summary.json").read_text())
    return StallRun(out, code, summary, stalled)


def _integrity(run: StallRun, mode: str) -> dict[str, Any]:
    rec = run.summary["roads"]["bumpy"][mode]["integrity"]
    assert rec is not None and set(rec) >= FIELDS, rec
    return rec


@pytest.mark.bus
def test_a_stalled_plant_overruns_and_never_falls_back(stall_run: StallRun) -> None:
    rec = _integrity(stall_run, "passive")
    assert rec["overruns"] >= 3, rec  # 20 ms is 10 ticks at 500 Hz, run back to back
    assert rec["max_start_jitter_us"] >= 0.5 * PLANT_STALL_S * 1e6, rec
    assert rec["fallbacks"] == 0 and rec["fallback_ticks"] == 0, rec
    # the catch-up burst is one sender's: no frame refused as forged, no second talker
    assert rec["auth_rejected"] == 0 and rec["second_talker"] == 0, rec


@pytest.mark.bus
def test_a_stalled_controller_falls_back_within_3_ticks(stall_run: StallRun) -> None:
    rec = _integrity(stall_run, "active")
    assert rec["fallbacks"] >= 1 and not rec["valid"], rec
    # ~150 samples at 500 Hz answered late (the queue, after SIGCONT) or never; zero force for
    # about as long
    assert rec["late_answers"] + rec["missing_answers"] >= 50, rec
    assert rec["fallback_ticks"] >= 50, rec
    with (stall_run.folder / "plant.mcap").open("rb") as fh:
        rows = [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(fh).iter_messages(
            topics=["/plant/truth"])]
    # the active test: the last road-test sequence in the log
    starts = [i for i, (_, r) in enumerate(rows) if r["mode"] == 2 and r["tick"] == 0]
    active = [(t, r) for t, r in rows[starts[-1]:] if r["mode"] == 2]
    forces = np.array([[r[f] for f in FORCE_FIELDS] for _, r in active])
    zero = np.all(forces == 0.0, axis=1)
    first = int(np.argmax(zero[100:])) + 100  # the fallback reached zero (the first ticks may
    assert zero[first:first + 50].all()       # start at 0)
    fbs = [fallback_at(forces[:, i], first) for i in range(4)]
    fb = max(fbs, key=lambda f: abs(f.onset_force))
    assert abs(fb.onset_force) > 1.0 and fb.ramp == ramp_ticks(), fbs  # a ramp, not a step
    held, onset = fb.held, first - fb.ramp  # onset: the last row of the held force
    # the oldest unanswered sample is the one of the first held tick (the rule: _ramps.py)
    dt = 1.0 / 500.0
    late = left_late([t for t, _ in active], [r["tick"] for _, r in active],
                     onset + 1 - held, dt)
    assert held_by_the_rule(fb, late, dt), (
        f"stale force held {held} ticks before the fallback; its sample left "
        f"{late * 1e3:.2f} ms late")
    assert np.abs(forces[-200:]).max() > 1.0  # and the loop came back after the stall


@pytest.mark.bus
def test_an_invalid_test_sets_the_exit_code(stall_run: StallRun) -> None:
    s = stall_run.summary
    assert s["valid"] is False and stall_run.code == EXIT_INVALID
    assert s["campaign"] == {"ran": False, "integrity": None}  # --model: no campaign
    assert final_exit_code(s, 0, allow_invalid=True) == 0  # what --allow-invalid returns
    md = (stall_run.folder / "summary.md").read_text()
    assert "ours active (INVALID)" in md and "| bumpy active | INVALID |" in md
