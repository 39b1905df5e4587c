"""Fuzz report: inputs per harness and the exceptions that escaped (printed, and written as JSON
to ``$SUSPENSION_BENCH_FUZZ_REPORT`` when set)."""

from __future__ import annotations

import json
import os
from typing import Any

import fuzzkit
import pytest


def _report() -> dict[str, Any]:
    return {
        "inputs": dict(fuzzkit.INPUTS),
        "total_inputs": sum(fuzzkit.INPUTS.values()),
        "escaped": {h: dict(c) for h, c in fuzzkit.ESCAPED.items()},
        "examples": fuzzkit.EXAMPLE,
    }


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not fuzzkit.INPUTS:
        return
    rep = _report()
    terminalreporter.section("fuzz")
    terminalreporter.write_line(f"inputs: {rep['total_inputs']} {rep['inputs']}")
    for harness, kinds in rep["escaped"].items():
        terminalreporter.write_line(f"escaped from {harness}: {kinds}")


def pytest_sessionfinish(session: pytest.Session) -> None:
    path = os.environ.get("SUSPENSION_BENCH_FUZZ_REPORT")
    if path and fuzzkit.INPUTS:
        with open(path, "w", encoding="utf-8") as f:
            json.dump(_report(), f, indent=2)
