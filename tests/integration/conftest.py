"""Fixtures shared by the integration tests.

One lockstep ``bench run`` (short campaign, then the bumpy road) serves two tests: the lockstep
vs offline comparison and ``bench identify`` on the recorded campaign. It is the slowest thing
the suite does, so it runs once per session.
"""

from __future__ import annotations

import os

import pytest
from _lockstep import LockstepRun, lockstep_bench_run


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> LockstepRun:
    return lockstep_bench_run(tmp_path_factory.mktemp("lockstep") / "run",
                              44100 + os.getpid() % 500)
