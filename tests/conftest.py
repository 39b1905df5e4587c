"""Shared test configuration.

Tests that open a udp_multicast bus must run inside the host-local namespace made by
``scripts/hostlocal`` (``make test`` does that); elsewhere they skip with the reason.
"""

from __future__ import annotations

import os
from pathlib import Path

# One BLAS thread, as the bench command sets it (tools/__init__.py): set before numpy loads.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures"


def in_hostlocal_namespace() -> bool:
    """True when the process runs where udp_multicast traffic cannot leave the host."""
    return os.environ.get("SUSPENSION_BENCH_NETNS") == "1" or (
        os.environ.get("SUSPENSION_BENCH_NO_NETNS") == "1"
    )


#: Session fixtures whose users run on one xdist worker (each worker would make its own).
SHARED_RUNS = ("lockstep_run",)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # under `-n 2 --dist loadgroup` (make test) a group runs on one worker: a module's tests
    # (its module fixtures made once), and every user of a shared run, whatever its module
    for item in items:
        shared = [f for f in SHARED_RUNS if f in getattr(item, "fixturenames", ())]
        item.add_marker(pytest.mark.xdist_group(shared[0] if shared
                                                else item.nodeid.split("::")[0]))
    if in_hostlocal_namespace():
        return
    skip = pytest.mark.skip(
        reason="opens a udp_multicast bus: run under scripts/hostlocal (make test)")
    for item in items:
        if "bus" in item.keywords:
            item.add_marker(skip)
