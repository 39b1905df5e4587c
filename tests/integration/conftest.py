"""Fixtures shared by the integration tests.

One lockstep ``bench run`` (short campaign, then the bumpy road) serves two tests: the lockstep
vs offline comparison and ``bench identify`` on the recorded campaign. It is the slowest thing
the suite does, so it runs once per session.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from _lockstep import LOCKSTEP_PERIODS, LOCKSTEP_SEED, LockstepRun

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> LockstepRun:
    out = tmp_path_factory.mktemp("lockstep") / "run"
    port = 44100 + os.getpid() % 500
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", "--clock", "lockstep", "--campaign-periods",
         str(LOCKSTEP_PERIODS), "--roads", "bumpy", "--seed", str(LOCKSTEP_SEED), "--port",
         str(port), "--out", str(out), "--json", "-"],
        cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return LockstepRun(out, json.loads(proc.stdout))
