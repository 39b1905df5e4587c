"""``bench test``: a scenario on the bus gives per-test verdicts, JUnit XML and exit code 1 when
one test fails (the skyhook example as the controller: no campaign, so one short run)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = """
name = "skyhook"
[[step]]
name = "bumpy passive"
kind = "road_test"
road = "bumpy"
mode = "passive"
[[step]]
name = "bumpy active"
kind = "road_test"
road = "bumpy"
mode = "active"
pass.rms_zddot_m = { ratio_max = 0.8 }
pass.peak_mu = { max = 1.0 }
[[step]]
name = "bumpy active, impossible"
kind = "road_test"
road = "bumpy"
mode = "active"
pass.rms_thetaddot = { ratio_max = 0.01 }
"""


@pytest.mark.bus
@pytest.mark.timeout(900)  # two node processes starting on a loaded 2-core host
def test_scenario_verdicts_and_junit(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(SCENARIO)
    port = 46300 + os.getpid() % 500
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "test", str(tmp_path / "s.toml"), "--controller",
         "examples.skyhook:Skyhook", "--clock", "lockstep", "--port", str(port), "--out",
         str(tmp_path / "run"), "--junit", str(tmp_path / "j.xml"), "--start-timeout", "200"],
        cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "PASS  bumpy active\n" in proc.stdout and "FAIL  bumpy active, impossible" in proc.stdout
    assert "skyhook: 2 of 3 passed" in proc.stdout
    assert proc.stdout.count("integrity: valid pass") == 3  # lockstep: every answer in time
    suite = ET.parse(tmp_path / "j.xml").getroot()
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("3", "1", "0")
    report = json.loads((tmp_path / "run" / "scenario.json").read_text())
    passive, active, again = (r["metrics"] for r in report["results"])
    assert all(r["integrity"]["ticks"] == 2150 for r in report["results"])
    assert active["rms_zddot_m"] < 0.8 * passive["rms_zddot_m"]
    assert again["rms_zddot_m"] == pytest.approx(active["rms_zddot_m"])  # lockstep repeats
