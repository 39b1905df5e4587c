"""Two processes on the udp bus in real time: short campaign, then passive and active on the
bumpy road; the closed loop must reduce the body acceleration, and the run folder be complete.

While that run is going, a second ``bench run`` on its bus, and one into its folder, are refused
at start (:mod:`tools.benchlock`): one line, exit code 2, no folder made for the refused run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

pytestmark = pytest.mark.realtime  # real-time nodes: run alone (make test)
ROOT = Path(__file__).resolve().parents[2]
PORT = 44900 + os.getpid() % 300


@dataclass(frozen=True)
class RealTimeRun:
    folder: Path
    summary: dict[str, Any]
    refused: dict[str, tuple[int, str]]  # the second run's case -> (exit code, its stderr)


def _refused(argv: list[str]) -> tuple[int, str]:
    proc = subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    return proc.returncode, proc.stderr


@pytest.fixture(scope="module")
def rt_run(tmp_path_factory: pytest.TempPathFactory) -> RealTimeRun:
    base = tmp_path_factory.mktemp("realtime")
    out = base / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "run", "--campaign-periods", "2", "--roads", "bumpy",
         "--port", str(PORT), "--out", str(out), "--json", str(base / "summary.json"),
         "--allow-invalid", "--start-timeout", "300"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    refused: dict[str, tuple[int, str]] = {}
    try:
        end = time.monotonic() + 300  # a hang guard (imports on a loaded host)
        while not (out / "plant.log").is_file():  # its nodes are starting: past every check
            assert proc.poll() is None and time.monotonic() < end, "bench run never started"
            time.sleep(0.2)
        refused["bus"] = _refused(["run", "--port", str(PORT), "--out", str(base / "other")])
        refused["folder"] = _refused(["run", "--port", str(PORT + 1), "--out", str(out)])
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-3000:]
    return RealTimeRun(out, json.loads((base / "summary.json").read_text()), refused)


@pytest.mark.bus
def test_a_second_run_on_the_bus_or_in_the_folder_is_refused(rt_run: RealTimeRun) -> None:
    lines = {}
    for case, (code, err) in rt_run.refused.items():
        got = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2 and len(got) == 1 and "Traceback" not in err, (case, err[-2000:])
        lines[case] = got[0]
    assert "another bench" in lines["bus"] and not (rt_run.folder.parent / "other").exists()
    assert "--out" in lines["folder"] and "another bench run is writing there" in lines["folder"]


@pytest.mark.bus
def test_bench_run_closed_loop_beats_passive(rt_run: RealTimeRun) -> None:
    out, s = rt_run.folder, rt_run.summary
    for name in ("plant.mcap", "controller.mcap", "model.npz", "summary.md", "summary.json"):
        assert (out / name).is_file(), name
    assert json.loads((out / "summary.json").read_text()) == s  # --json FILE: the same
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
