"""No silent loss, no hang: a full disk or a killed MCAP writer stops the node safely and fails
the run; lost result frames are repeated until the rig has them.

The node says so in one line and exits with ``EXIT_LOG_FAILED``; ``bench run`` exits non-zero
with the reason in a complete ``summary.json`` (space for it is held from the start), never a
traceback. The disk-full case runs on a 3 MB tmpfs mounted in the test's private mount
namespace (``scripts/hostlocal`` makes one; root only, else skipped).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools.nodelog import EXIT_LOG_FAILED

ROOT = Path(__file__).resolve().parents[2]
BASE_PORT = 46100 + os.getpid() % 300


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _find(pid: int, needle: str) -> int | None:
    for child in _children(pid):
        if needle in _cmdline(child):
            return child
    return None


@pytest.fixture()
def small_disk(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A 3 MB tmpfs (mounted in this process's mount namespace, unmounted after)."""
    if os.geteuid() != 0 or os.environ.get("SUSPENSION_BENCH_NETNS") != "1":
        pytest.skip("needs root inside scripts/hostlocal's private mount namespace")
    disk = tmp_path / "disk"
    disk.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(disk)], check=True)
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


@pytest.mark.bus
def test_disk_full_under_lockstep_fails_the_run_with_a_summary(small_disk: Path,
                                                               tmp_path: Path) -> None:
    out = small_disk / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", "--clock", "lockstep", "--campaign-periods",
         "2", "--roads", "bumpy", "--port", str(BASE_PORT), "--out", str(out), "--start-timeout",
         "300"],
        cwd=ROOT, capture_output=True, text=True, timeout=700)  # a hang guard only
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    summary = json.loads((out / "summary.json").read_text())  # whole, not 0 bytes
    assert "No space left on device" in summary["error"]
    assert EXIT_LOG_FAILED in summary["exit_codes"].values()
    logs = (out / "plant.log").read_text() + (out / "controller.log").read_text()
    assert "Traceback" not in logs
    assert not list(out.glob(".*.tmp"))  # no half-written file left


@pytest.mark.realtime
@pytest.mark.bus
def test_killed_writer_stops_the_plant_and_fails_the_run(tmp_path: Path, model: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "run", "--model", str(model), "--roads", "bumpy",
         "--port", str(BASE_PORT + 1), "--out", str(out), "--json", "-", "--start-timeout", "300"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    writer = None
    deadline = time.monotonic() + 350.0  # a hang guard (slow imports on a loaded host)
    while writer is None and time.monotonic() < deadline and proc.poll() is None:
        log = out / "controller.log"
        if log.is_file() and "phase closed_loop" in log.read_text(errors="replace"):
            plant = _find(proc.pid, " sim ")
            writer = None if plant is None else _find(plant, "bridge.mcap_proc")
        time.sleep(0.2)
    assert writer is not None, "no plant MCAP writer found"
    time.sleep(1.0)
    os.kill(writer, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr[-2000:]
    assert "Traceback" not in stderr
    summary = json.loads(stdout)
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["exit_codes"]["plant"] == EXIT_LOG_FAILED
    assert "killed by signal 9" in summary["error"]
    plant_log = (out / "plant.log").read_text()
    assert "forces zero, plant stopped" in plant_log and "Traceback" not in plant_log
    assert json.loads((out / "plant.json").read_text())["mcap"]["error"]


@pytest.mark.realtime
@pytest.mark.bus
def test_lost_result_frames_reach_the_rig_on_a_repeat(tmp_path: Path, model: Path) -> None:
    """60 % of the plant's PLANT_Result frames dropped (seeded): with the result sent 3 times a
    test, some value of the two tests missed all three about 97 % of the time and the rig
    waited 146 s to fail; the repeats now get every value through."""
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", "--model", str(model), "--roads", "bumpy",
         "--port", str(BASE_PORT + 2), "--out", str(out), "--json", "-", "--start-timeout",
         "300", "--plant-faults", "drop=0.6,ids=0x200,direction=tx,seed=3",
         "--allow-invalid"],  # a loaded host misses deadlines: not what is tested here
        cwd=ROOT, capture_output=True, text=True, timeout=700)  # a hang guard only
    plant = json.loads((out / "plant.json").read_text())
    why = (proc.stderr[-1500:], plant["faults"], plant["frames"]["sent"].get("PLANT_Result"))
    assert proc.returncode == 0, why
    summary = json.loads(proc.stdout)
    assert summary["error"] is None
    assert summary["results_seen_by_rig"] == 2
    assert set(summary["roads"]["bumpy"]) == {"passive", "active"}
    faults = plant["faults"]
    assert faults["drop"] > 0.4 * faults["frames"] > 0  # the frames really were lost
