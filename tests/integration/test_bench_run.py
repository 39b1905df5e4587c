"""Two processes on the udp bus in real time: short campaign, then passive and active on the
bumpy road; the closed loop must reduce the body acceleration, and the run folder be complete."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[2]
PORT = 44900 + os.getpid() % 300


@pytest.mark.bus
def test_bench_run_closed_loop_beats_passive(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", "--campaign-periods", "2", "--roads", "bumpy",
         "--port", str(PORT), "--out", str(out), "--json", "-", "--allow-invalid"],
        cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads(proc.stdout)
    for name in ("plant.mcap", "controller.mcap", "model.npz", "summary.md", "summary.json"):
        assert (out / name).is_file(), name
    assert json.loads((out / "summary.json").read_text()) == s
    assert s["bus"]["interface"] == "udp_multicast" and s["bus"]["port"] == PORT
    assert s["rate_hz"] == 500.0 and 20.0 < s["campaign_s"] < 30.0
    assert len(s["identification"]["fit_percent"]) == 3
    assert min(s["identification"]["fit_percent"]) > 90.0
    bumpy = s["roads"]["bumpy"]
    assert bumpy["active"]["rms_zddot_m"] < 0.6 * bumpy["passive"]["rms_zddot_m"]
    assert max(bumpy["passive"]["peak_force_n"]) == 0.0
    for key in ("controller", "round_trip"):
        assert {"p50", "p99", "max"} <= set(s["latency_us"][key])
    assert s["deadline_misses"]["ticks"] > 10_000
    # every test and the campaign say whether their result is the controller's (a loaded host
    # may make them invalid: --allow-invalid keeps the exit code 0 then)
    camp = s["campaign"]["integrity"]
    assert s["campaign"]["ran"] and camp["mode"] == "campaign"
    assert camp["ticks"] >= 0.99 * s["campaign_s"] * 500  # the excitation, not the fit
    tests = [bumpy[m]["integrity"] for m in ("passive", "active")]
    for rec in (camp, *tests):
        assert rec["valid"] == (rec["fallbacks"] == 0
                                and rec["deadline_misses"] <= 0.001 * rec["ticks"]), rec
    assert [t["ticks"] for t in tests] == [2150, 2150]
    assert s["valid"] == all(r["valid"] for r in (camp, *tests))
    assert "## Integrity" in (out / "summary.md").read_text()
    for node in ("plant", "controller"):
        assert {"sent", "received", "e2e_errors"} <= set(s["frames"][node])
    for name in ("plant.mcap", "controller.mcap"):
        with (out / name).open("rb") as fh:
            summary = make_reader(fh).get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count > 10_000
    with (out / "controller.mcap").open("rb") as fh:
        names = [a.name for a in make_reader(fh).iter_attachments()]
    assert "model.npz" in names
