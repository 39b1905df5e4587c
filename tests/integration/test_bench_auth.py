"""The authenticated control plane against rogue nodes: real processes on the udp bus.

Each test runs ``bench run --model`` (passive and active on the bumpy road, lockstep unless the
attack needs real time)
beside a rogue process (``_rogue.py``). Findings of the issue: 1, a rogue that follows every
actuator frame with counter + 1 and 5 kN; 2, forged plant status, bench commands and post
frames; 3, frames recorded in an earlier run with the same key file replayed; and a restarted
controller admitted again by a running plant.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
ROGUE = Path(__file__).with_name("_rogue.py")
PORT = 46100 + os.getpid() % 300


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def rogue(mode: str, port: int, path: Path | None = None) -> subprocess.Popen[bytes]:
    argv = [sys.executable, str(ROGUE), mode, str(port), *([str(path)] if path else [])]
    return subprocess.Popen(argv, cwd=ROOT, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def bench_run(out: Path, port: int, model: Path, *extra: str) -> tuple[int, dict[str, Any]]:
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", "--clock", "lockstep", "--model", str(model),
         "--roads", "bumpy", "--port", str(port), "--out", str(out), "--json", "-",
         "--start-timeout", "120", *extra],
        cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=400)
    assert proc.stdout, proc.stderr[-2000:]
    return proc.returncode, json.loads(proc.stdout)


def stop(p: subprocess.Popen[bytes]) -> None:
    p.send_signal(signal.SIGTERM)
    p.wait(10)


def integrity(summary: dict[str, Any], mode: str) -> dict[str, Any]:
    return summary["roads"]["bumpy"][mode]["integrity"]


@pytest.mark.realtime
def test_a_rogue_actuator_sender_moves_nothing_and_the_tests_are_invalid(
        tmp_path: Path, model: Path) -> None:
    r = rogue("act", PORT)
    try:
        time.sleep(1.0)  # the lone-bench probe must not hear it: it only answers ACT frames
        # real time, as in the issue: under lockstep a slow rogue's copy comes too late
        rc, summary = bench_run(tmp_path / "run", PORT, model, "--clock", "realtime")
    finally:
        stop(r)
    passive = summary["roads"]["bumpy"]["passive"]
    assert passive["peak_force_n"] == [0.0, 0.0, 0.0, 0.0]  # was 5 kN on 2,050 of 2,150 ticks
    assert max(passive["peak_mu"]) < 1.0
    for mode in ("passive", "active"):
        rec = integrity(summary, mode)
        assert rec["auth_rejected"] > 100 and not rec["valid"]
    assert rc == 3 and summary["valid"] is False  # exit 3: not every result is the controller's
    plant = json.loads((tmp_path / "run" / "plant.json").read_text())
    assert plant["auth"]["verified"]["mac"] > 200


def test_forged_status_commands_and_posts_are_refused(tmp_path: Path, model: Path) -> None:
    r = rogue("plane", PORT + 1)
    try:
        time.sleep(1.0)
        rc, summary = bench_run(tmp_path / "run", PORT + 1, model, "--allow-invalid")
    finally:
        stop(r)
    assert rc == 0 and summary["error"] is None  # no road test aborted by a forged command
    roads = summary["roads"]["bumpy"]
    # the closed loop was not restarted by a forged Tick = 0: active beats passive as usual
    assert roads["active"]["rms_zddot_m"] < 0.5 * roads["passive"]["rms_zddot_m"]
    ctrl = json.loads((tmp_path / "run" / "controller.json").read_text())
    plant = json.loads((tmp_path / "run" / "plant.json").read_text())
    assert ctrl["auth"]["verified"]["untagged"] > 10  # forged PLANT_Status held, never used
    assert plant["auth"]["verified"]["untagged"] > 10  # forged POST_* / BENCH_Command
    assert not integrity(summary, "active")["valid"]


@pytest.mark.parametrize("shared_key", [True])
def test_frames_replayed_from_an_earlier_run_with_the_same_key_fail(
        tmp_path: Path, model: Path, shared_key: bool) -> None:
    key = tmp_path / "shared.key"
    key.write_text(os.urandom(32).hex())
    rec_file = tmp_path / "recorded.json"
    r = rogue("record", PORT + 2, rec_file)
    try:
        time.sleep(1.0)
        bench_run(tmp_path / "first", PORT + 2, model, "--auth-key-file", str(key),
                  "--allow-invalid")
    finally:
        stop(r)
    assert len(json.loads(rec_file.read_text())) >= 500
    r = rogue("replay", PORT + 2, rec_file)
    try:
        _, summary = bench_run(tmp_path / "second", PORT + 2, model, "--auth-key-file",
                                str(key), "--allow-invalid")
    finally:
        stop(r)
    plant = json.loads((tmp_path / "second" / "plant.json").read_text())
    v = plant["auth"]["verified"]
    assert v["mac"] + v["sync_mac"] > 500
    passive, active = (summary["roads"]["bumpy"][m] for m in ("passive", "active"))
    assert passive["peak_force_n"] == [0.0, 0.0, 0.0, 0.0]
    assert integrity(summary, "active")["fallbacks"] == 0  # the real controller kept its place
    assert active["rms_zddot_m"] < 0.5 * passive["rms_zddot_m"]


@pytest.mark.realtime
def test_a_restarted_controller_is_admitted_without_restarting_the_plant(
        tmp_path: Path, model: Path) -> None:
    port = PORT + 3
    env = {**_env(), "SUSPENSION_BENCH_AUTH_KEY": os.urandom(32).hex(),
           "SUSPENSION_BENCH_AUTH_SESSION": os.urandom(8).hex()}
    base = [sys.executable, "-m", "tools.cli"]

    def node(cmd: str, log: Path, *argv: str) -> subprocess.Popen[bytes]:
        with log.open("wb") as fh:
            return subprocess.Popen([*base, cmd, "--port", str(port), *argv], cwd=ROOT,
                                    env=env, stdout=fh, stderr=subprocess.STDOUT)

    def up(log: Path, what: str) -> None:  # started (imports take seconds on a loaded host)
        end = time.monotonic() + 120
        while what not in log.read_text(errors="replace"):
            assert time.monotonic() < end, log.read_text()
            time.sleep(0.2)

    plant = node("sim", tmp_path / "plant.log", "--stats", str(tmp_path / "plant.json"))
    stats = [tmp_path / f"ctrl{i}.json" for i in (1, 2)]
    try:
        up(tmp_path / "plant.log", "bench sim: plant at")
        for i in (0, 1):  # the first controller, then a restarted one
            log = tmp_path / f"ctrl{i}.log"
            ctrl = node("control", log, "--model", str(model), "--no-progress", "--stats",
                        str(stats[i]))
            up(log, "bench control: controller at")
            time.sleep(4.0)
            stop(ctrl)
    finally:
        stop(plant)
    p = json.loads((tmp_path / "plant.json").read_text())
    sent = [json.loads(s.read_text())["frames"]["sent"].get("ACT_FL", 0) for s in stats]
    got = p["frames"]["received"].get("ACT_FL", 0)
    assert sent[1] > 100  # a loaded host's real-time plant may tick far below 500 Hz
    # every frame of both got in but the second controller's first ones, which may be
    # refused until its next epoch (<= 1 s; none were in the run of the commit)
    assert got >= sent[0] + sent[1] - 600, (got, sent, p["auth"])
    assert p["auth"]["verified"]["mac"] <= 600


@pytest.mark.realtime
def test_a_second_talker_is_found_and_the_test_invalid_without_authentication(
        tmp_path: Path, model: Path) -> None:
    r = rogue("act", PORT + 4)
    try:
        time.sleep(1.0)
        rc, summary = bench_run(tmp_path / "run", PORT + 4, model, "--no-auth", "--clock",
                                "realtime")
    finally:
        stop(r)
    recs = [integrity(summary, m) for m in ("passive", "active")]
    assert all(r["second_talker"] >= 1 and not r["valid"] for r in recs), recs
    assert rc == 3
    plant = json.loads((tmp_path / "run" / "plant.json").read_text())
    assert set(plant["auth"]["second_talker"]) & {"ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR"}
