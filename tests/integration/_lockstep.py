"""The shared lockstep run of the integration tests (fixture ``lockstep_run`` in conftest.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]

LOCKSTEP_SEED = 3
LOCKSTEP_PERIODS = 2


@dataclass(frozen=True)
class LockstepRun:
    """A finished ``bench run --clock lockstep``: its folder and its summary JSON."""

    folder: Path
    summary: dict[str, Any]


def lockstep_bench_run(out: Path, port: int, *extra: str) -> LockstepRun:
    """``bench run --clock lockstep`` (short campaign, bumpy road) into ``out``, plus ``extra``."""
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", *extra, "--clock", "lockstep",
         "--campaign-periods", str(LOCKSTEP_PERIODS), "--roads", "bumpy", "--seed",
         str(LOCKSTEP_SEED), "--port", str(port), "--out", str(out), "--json", "-"],
        cwd=ROOT, capture_output=True, text=True, timeout=400)  # a hang guard only
    assert proc.returncode == 0, proc.stderr[-2000:]
    return LockstepRun(out, json.loads(proc.stdout))
