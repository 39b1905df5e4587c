"""Fixtures shared by the integration tests.

One lockstep ``bench run`` (short campaign, then the bumpy road) serves the lockstep vs offline
comparison, ``bench identify`` on the recorded campaign and the MCAP checks; one saved model
serves every test that starts a controller from ``--model``. Both are made once per session
(per worker under ``-n 2``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from _lockstep import LockstepRun, lockstep_bench_run

from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig
from sim.plant import Plant
from sim.vehicle import resolve_vehicle
from tools.offline import run_campaign


@pytest.fixture(scope="session")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> LockstepRun:
    return lockstep_bench_run(tmp_path_factory.mktemp("lockstep") / "run",
                              44100 + os.getpid() % 500)


@pytest.fixture(scope="session")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A saved controller model from a short offline campaign (read only: one per session)."""
    vehicle = resolve_vehicle(None)
    session = ControllerSession(SessionConfig(nominal=vehicle.params),
                                multisine_plan(500.0, n_periods=2))
    run_campaign(session, Plant(vehicle, seed=1))
    path = tmp_path_factory.mktemp("model") / "model.npz"
    session.save_model(path)
    return path
