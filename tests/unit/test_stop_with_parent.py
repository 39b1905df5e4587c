"""A node started by ``bench run`` stops when ``bench run`` dies, even by SIGKILL (real
processes: a parent that starts a child as ``bench run`` starts its nodes, then is killed)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tools.runfiles import PARENT_ENV, stop_with_parent

ROOT = Path(__file__).resolve().parents[2]
# the child: a node's StopFlag, polled as a node loop polls it; prints when it stops
CHILD = """
import sys, time
from tools.runfiles import StopFlag
stop = StopFlag().install()
print("up", flush=True)
end = time.monotonic() + 20
while not stop() and time.monotonic() < end:
    time.sleep(0.01)
print("stopped" if stop() else "ran on", flush=True)
"""
# the parent: starts the child with PARENT_ENV set to itself, says the child's pid, waits
PARENT = """
import os, subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", sys.argv[1]], stdout=open(sys.argv[2], "w"),
                         env={**os.environ, sys.argv[3]: str(os.getpid())})
print(child.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_node_stops_when_bench_run_is_killed(tmp_path: Path) -> None:
    out = tmp_path / "child.txt"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    parent = subprocess.Popen([sys.executable, "-c", PARENT, CHILD, str(out), PARENT_ENV],
                              stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    assert parent.stdout is not None
    child_pid = int(parent.stdout.readline())
    end = time.monotonic() + 30
    while "up" not in out.read_text() and time.monotonic() < end:
        time.sleep(0.05)
    parent.kill()  # SIGKILL: no handler of the parent runs
    parent.wait()
    while time.monotonic() < end and "stopped" not in out.read_text():
        time.sleep(0.05)
    assert out.read_text().split() == ["up", "stopped"]
    with pytest.raises(ProcessLookupError):  # the child exited (reaped by init)
        for _ in range(100):
            os.kill(child_pid, 0)
            time.sleep(0.05)


def test_a_parent_already_gone_is_told_and_no_parent_is_fine() -> None:
    assert stop_with_parent({}) is True  # started by hand: nothing asked
    assert stop_with_parent({PARENT_ENV: str(os.getppid())}) is True
    gone = 2**22 + 12345  # above pid_max's default: no such parent
    if sys.platform.startswith("linux"):
        assert stop_with_parent({PARENT_ENV: str(gone)}) is False
