"""The shared lockstep run of the integration tests (fixture ``lockstep_run`` in conftest.py)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

LOCKSTEP_SEED = 3
LOCKSTEP_PERIODS = 2


@dataclass(frozen=True)
class LockstepRun:
    """A finished ``bench run --clock lockstep``: its folder and its summary JSON."""

    folder: Path
    summary: dict[str, Any]
