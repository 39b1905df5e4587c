"""Benchmarks behind ``make bench``: each ``<name>_bench.py`` module has ``run() -> dict``.

Results are written as JSON under ``bench/results/<name>.json``. Speed goals are judged as ratios
measured in one run (this machine is shared and noisy), never asserted in tests.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parents[1] / "bench" / "results"


def write_result(name: str, result: dict[str, Any]) -> Path:
    """Write one benchmark's result with the machine and time it ran on."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    payload = {
        "benchmark": name,
        "unix_time": time.time(),
        "machine": {"python": platform.python_version(), "platform": platform.platform()},
        "result": result,
    }
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    return path
