"""``bench identify`` on a recorded campaign reproduces the live model.

The session's lockstep ``bench run`` (tests/integration/conftest.py: short campaign, bumpy
road); then the identification is re-run from the controller's MCAP (must be bit-identical),
the plant's MCAP and a candump copy of the controller's frames (bridge.logs writers).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest
from _lockstep import LOCKSTEP_SEED, LockstepRun

from bridge.logs import iter_frames

ROOT = Path(__file__).resolve().parents[2]


def _identify(logs: dict[str, Path], model: Path, out: Path) -> dict[str, dict]:
    """``bench identify`` of each log, all at once (separate processes: offline work)."""
    procs = {name: subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "identify", str(log), "--out", str(out / f"{name}.npz"),
         "--compare", str(model), "--campaign-periods", "2", "--plan-seed", str(LOCKSTEP_SEED),
         "--json", "-"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, log in logs.items()}
    res = {}
    for name, proc in procs.items():
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, (name, stderr[-2000:])
        res[name] = json.loads(stdout)
    return res


@pytest.mark.bus
def test_identify_from_logs_reproduces_the_live_model(lockstep_run: LockstepRun,
                                                      tmp_path: Path) -> None:
    run = lockstep_run.folder
    model = run / "model.npz"
    assert model.is_file()
    # a candump log of the controller's received frames
    dump = tmp_path / "campaign.log"
    with can.Logger(str(dump)) as writer:
        for msg in iter_frames(run / "controller.mcap"):
            if msg.is_rx:
                writer.on_message_received(msg)
    res = _identify({"c": run / "controller.mcap", "p": run / "plant.mcap", "d": dump}, model,
                    tmp_path)
    assert res["c"]["compare"]["max_abs_diff"] == 0.0
    with np.load(model) as a, np.load(tmp_path / "c.npz") as b:
        np.testing.assert_array_equal(a["K"], b["K"])
        np.testing.assert_array_equal(a["model_A"], b["model_A"])
    # the plant's log: the same frames unless the bus lost some (none expected on lo)
    with np.load(model) as a, np.load(tmp_path / "p.npz") as b:
        np.testing.assert_allclose(b["K"], a["K"], rtol=1e-6, atol=1e-9)
    assert res["d"]["compare"]["max_abs_diff"] < 1e-9
