"""A flood of random frames cannot hurt the car, and a result it touched says so.

One real-time ``bench run --no-auth`` (E2E only, as with a third-party ECU; with authentication,
the default, no flood frame has a MAC and every one is refused) with a saved model on the bumpy
road, while a rogue process (:mod:`tools.flood`)
sends 8 kHz of random 8-byte frames on the four ``ACT_*`` and the three ``IMU_*`` IDs: what
classic CAN at 1 Mbit/s carries. About one frame in 256 passes CRC-8 by chance. Asserted: the
plant counted the frames it rejected, no force moved more than the rate limit in a tick, the
passive test stayed at zero force, and a test with a frame out of counter step (a lucky one) is
invalid, says why, and makes ``bench run`` exit 3.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from bridge.protocol import ACT, FrameId
from sim.node_config import PlantNodeConfig
from sim.truth import FORCE_FIELDS
from tools.run_integrity import EXIT_INVALID

pytestmark = pytest.mark.realtime  # real-time nodes: run alone (make test)
ROOT = Path(__file__).resolve().parents[2]
PORT = 45900 + os.getpid() % 300
RATE_HZ = 8000.0
IDS = ",".join(hex(FrameId[n]) for n in (*ACT, "IMU_X", "IMU_Y", "IMU_Z"))


def _truth(path: Path) -> list[dict[str, Any]]:
    with path.open("rb") as fh:
        return [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(
            topics=["/plant/truth"])]


@pytest.fixture(scope="module")
def flood_run(tmp_path_factory: pytest.TempPathFactory, model: Path) -> dict[str, Any]:
    base = tmp_path_factory.mktemp("flood")
    out = base / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "run", "--model", str(model), "--roads", "bumpy",
         "--port", str(PORT), "--out", str(out), "--json", str(base / "summary.json"),
         "--start-timeout", "120", "--no-auth"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    rogue = None
    lines = []
    assert proc.stderr is not None
    try:
        for line in proc.stderr:
            lines.append(line)
            # once bench run has checked the bus is its own and started the nodes: the rogue
            # floods every road test, from before the first to after the last
            if line.startswith("bench run: ") and rogue is None:
                rogue = subprocess.Popen(
                    [sys.executable, "-m", "tools.flood", "--port", str(PORT), "--rate",
                     str(RATE_HZ), "--ids", IDS, "--seconds", "600", "--seed", "7"],
                    cwd=ROOT, stdout=subprocess.PIPE, text=True)
        code = proc.wait(300)
    finally:
        if rogue is not None:
            rogue.terminate()
    assert rogue is not None, "".join(lines[-20:])
    flood_out, _ = rogue.communicate(timeout=20)
    flood_out = flood_out.splitlines()[-1]  # after the "flooding" line
    flood = json.loads(flood_out)
    (base / "flood.json").write_text(flood_out)
    return {"code": code, "out": out, "rate": flood["sent"] / flood["seconds"],
            "summary": json.loads((base / "summary.json").read_text()),
            "stderr": "".join(lines[-30:])}


@pytest.mark.bus
def test_the_flood_ran_and_every_test_counted_what_it_rejected(flood_run: dict) -> None:
    roads = flood_run["summary"]["roads"]["bumpy"]
    # a loaded host gives the rogue less CPU than it asks for; it still floods at kHz
    assert flood_run["rate"] > 0.25 * RATE_HZ, flood_run["rate"]
    for mode in ("passive", "active"):
        rec = roads[mode]["integrity"]
        # 4 of the 7 IDs are the plant's: ~4.5 kHz of command frames, nearly all bad CRC
        assert rec["rejected_frames"] > 1000, (mode, rec)


@pytest.mark.bus
def test_no_force_moves_more_than_the_rate_limit_in_a_tick(flood_run: dict) -> None:
    rows = [r for r in _truth(flood_run["out"] / "plant.mcap") if r["mode"] == 2]
    forces = np.array([[r[f] for f in FORCE_FIELDS] for r in rows])
    ticks = np.array([r["tick"] for r in rows])
    cfg = PlantNodeConfig()
    same_test = np.diff(ticks) == 1
    steps = np.abs(np.diff(forces, axis=0))[same_test]
    assert steps.max() <= cfg.force_rate_limit / cfg.rate_hz + 1e-6, steps.max()
    starts = np.flatnonzero(ticks == 0)
    assert len(starts) == 2
    passive = forces[starts[0]:starts[1]]
    assert np.all(passive == 0.0)  # passive whatever the bus says
    assert np.abs(forces[starts[1]:]).max() > 100.0  # the active test was active


@pytest.mark.bus
def test_a_test_the_flood_reached_is_invalid_and_says_why(flood_run: dict) -> None:
    s = flood_run["summary"]
    recs = [s["roads"]["bumpy"][m]["integrity"] for m in ("passive", "active")]
    for rec in recs:
        if rec["suspect_frames"]:
            assert not rec["valid"] and any("counter step" in w for w in rec["why"]), rec
    assert sum(r["suspect_frames"] for r in recs) > 0  # ~1 in 256 of ~40,000 frames
    assert not s["valid"] and flood_run["code"] == EXIT_INVALID, flood_run["stderr"]
    md = (flood_run["out"] / "summary.md").read_text()
    assert "command frames out of counter step" in md
