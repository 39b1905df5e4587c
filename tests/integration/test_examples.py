"""The examples run: the skyhook controller on the public API, and "my ECU in Python" (python-can
and cantools only) as the device under test of ``bench run --dut controller``; ``--dut plant``
against an external ``bench sim`` with the skyhook loaded by ``--controller PKG.MODULE:CLASS``.
"""

from __future__ import annotations

import ast
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from sim.metrics import trace_metrics
from sim.plant import Plant
from tools.cmd_simulate import build_road, build_vehicle
from tools.offline import run_controlled

ROOT = Path(__file__).resolve().parents[2]
SKYHOOK = "examples.skyhook:Skyhook"


@pytest.mark.parametrize("road_name", ["bumpy", "iso-C"])
def test_skyhook_beats_passive_offline(road_name: str) -> None:
    vehicle = build_vehicle(None)
    road = build_road(road_name, None, None, vehicle, 500.0, 0)
    out = run_controlled(vehicle, road, SKYHOOK)
    m, p = out["metrics"], out["passive_metrics"]
    for name in ("rms_zddot_m", "rms_thetaddot", "rms_phiddot"):
        assert m[name] < 0.8 * p[name], name
    assert max(m["peak_mu"]) < 1.0
    assert "oracle_metrics" not in out  # nothing identified: no oracle to compare with


def test_my_ecu_imports_only_python_can_and_cantools() -> None:
    tree = ast.parse((ROOT / "examples" / "my_ecu.py").read_text())
    mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
            for a in n.names}
    mods |= {n.module.split(".")[0] for n in ast.walk(tree)
             if isinstance(n, ast.ImportFrom) and n.module}
    assert mods - set(sys.stdlib_module_names) == {"can", "cantools"}


def _bench(*argv: str, timeout: float = 400) -> dict[str, Any]:
    proc = subprocess.run([sys.executable, "-m", "tools.cli", *argv, "--json", "-"], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return dict(json.loads(proc.stdout))


def _ratio(summary: dict[str, Any], name: str) -> float:
    road = summary["roads"]["bumpy"]
    return float(road["active"][name] / road["passive"][name])


@pytest.mark.bus
@pytest.mark.timeout(900)  # two node processes starting on a loaded 2-core host
def test_dut_controller_tests_my_ecu(tmp_path: Path) -> None:
    port = 45100 + os.getpid() % 500
    ecu = subprocess.Popen([sys.executable, "examples/my_ecu.py", "--port", str(port)],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        s = _bench("run", "--dut", "controller", "--clock", "lockstep", "--roads", "bumpy",
                   "--port", str(port), "--out", str(tmp_path / "run"), "--start-timeout", "200")
    finally:
        ecu.send_signal(signal.SIGINT)
        ecu_out = ecu.communicate(timeout=60)[0]
    assert s["dut"] == "controller" and set(s["exit_codes"]) == {"plant"}
    assert s["valid"] is True and s["campaign"]["ran"] is False  # no campaign, none judged
    assert not (tmp_path / "run" / "controller.mcap").exists()
    assert s["campaign_s"] is None  # no campaign unless asked
    # every road-test tick waited for the ECU's answer, and the ECU's damper acted
    assert set(s["deadline_misses"]["lockstep_timeouts_by_mode"]) <= {"idle"}
    assert _ratio(s, "rms_thetaddot") < 0.8 and _ratio(s, "rms_phiddot") < 0.8
    answered = int(ecu_out.split("answered")[1].split()[0])
    assert answered >= s["deadline_misses"]["ticks"] - 5


@pytest.mark.bus
@pytest.mark.timeout(900)  # two node processes starting on a loaded 2-core host
def test_dut_plant_runs_our_controller_against_an_external_plant(tmp_path: Path) -> None:
    port = 45700 + os.getpid() % 500
    plant = subprocess.Popen([sys.executable, "-m", "tools.cli", "sim", "--clock", "lockstep",
                              "--port", str(port)], cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    try:
        s = _bench("run", "--dut", "plant", "--controller", SKYHOOK, "--clock", "lockstep",
                   "--roads", "bumpy", "--port", str(port), "--out", str(tmp_path / "run"),
                   "--start-timeout", "200", "--allow-invalid")
    finally:
        plant.send_signal(signal.SIGINT)
        plant.wait(60)
    assert s["dut"] == "plant" and set(s["exit_codes"]) == {"controller"}
    # an external plant sends no integrity record: the bench cannot vouch for its results
    assert s["valid"] is False
    assert not (tmp_path / "run" / "plant.mcap").exists()
    # the metrics are the external plant's PLANT_Result frames: its passive run, offline
    vehicle = build_vehicle(None)
    plant_ = Plant(vehicle, seed=0)
    truth = trace_metrics(plant_.run(build_road("bumpy", None, None, vehicle, 500.0, 0).v),
                          plant_.params, 500.0)
    passive = s["roads"]["bumpy"]["passive"]
    assert passive["rms_zddot_m"] == pytest.approx(truth["rms_zddot_m"], rel=1e-3)
    assert passive["rms_eta"] == pytest.approx(truth["rms_eta"], rel=1e-3)
    assert _ratio(s, "rms_zddot_m") < 0.8 and _ratio(s, "rms_thetaddot") < 0.8


@pytest.mark.bus
@pytest.mark.timeout(900)  # a plant, an ECU and a pytest process starting on a loaded host
def test_a_users_pytest_file_tests_my_ecu_through_the_plugin() -> None:
    """examples/test_my_ecu.py with the plugin loaded by name (as the pytest11 entry point
    does once the package is installed); the plant and the ECU meet on their own udp port."""
    env = {**os.environ, "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-p", "tools.pytest_plugin", "-q",
                           "-p", "no:cacheprovider", "examples/test_my_ecu.py",
                           "--bench-port", str(46800 + os.getpid() % 500)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=850)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "1 passed" in proc.stdout
