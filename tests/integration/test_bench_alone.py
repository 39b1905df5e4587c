"""A bus with another bench's plant on it is refused at start (a second ``bench run`` on the
bus or in the folder of a running one: tests/integration/test_bench_run.py).

``bench run`` listens for another bench's frames and holds a lock per bus and per run folder
before it starts its nodes (:mod:`tools.benchlock`): one line, exit code 2, and no folder made
for the refused run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BASE_PORT = 46500 + os.getpid() % 300


def _bench(*argv: str, log: Path | None = None) -> subprocess.Popen[str]:
    out = subprocess.PIPE if log is None else log.open("w")
    return subprocess.Popen([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT, stdout=out,
                            stderr=subprocess.STDOUT if log is not None else subprocess.PIPE,
                            text=True)


def _refused(argv: list[str]) -> str:
    proc = subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def _wait_for(path: Path, text: str, proc: subprocess.Popen[str], timeout: float = 300) -> None:
    end = time.monotonic() + timeout  # a hang guard (imports on a loaded host)
    while time.monotonic() < end and proc.poll() is None:
        if path.is_file() and text in path.read_text(errors="replace"):
            return
        time.sleep(0.2)
    raise AssertionError(f"{text!r} never in {path}")


@pytest.mark.bus
def test_a_bus_with_a_plant_on_it_is_refused(tmp_path: Path) -> None:
    port = str(BASE_PORT)
    sim = _bench("sim", "--port", port, log=tmp_path / "sim.log")
    try:
        _wait_for(tmp_path / "sim.log", "plant at", sim)
        time.sleep(0.5)
        line = _refused(["run", "--port", port, "--out", str(tmp_path / "run")])
    finally:
        sim.send_signal(signal.SIGINT)
        sim.wait(30)
    assert "another bench is running on it" in line and "PLANT_Status" in line
    assert not (tmp_path / "run").exists()
