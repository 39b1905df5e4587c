"""The look-ahead controller: offline against the LQG on both roads, and over a lockstep bus."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _lockstep import ROOT

from controller.api import ControllerSetup
from controller.lookahead import LookaheadController
from controller.lqg_controller import LqgController
from fullcar.paper import rms_rows
from sim.lookahead import LookaheadConfig
from sim.metrics import trace_metrics
from sim.plant import Plant
from sim.roads import make_road
from sim.vehicle import resolve_vehicle
from tools.offline import controlled_road_test

#: The look-ahead controller may lose at most this fraction of a tyre-load row to the LQG: on
#: the bumpy road 20 % (the road-adaptive LQG's front-left tyre load is ~15 % lower), on ISO C
#: 5 % (both rough-road gains hold the tyre loads below passive: docs/control.md).
TYRE_MARGIN = {"bumpy": 0.20, "iso-C": 0.05}


@pytest.mark.parametrize("road_name", ["bumpy", "iso-C"])
def test_lookahead_beats_the_lqg_on_the_body_and_on_average(model: Path,
                                                            road_name: str) -> None:
    vehicle = resolve_vehicle(None).with_noise("realistic")
    road = make_road(road_name, wheelbase=vehicle.params.wheelbase, seed=2)
    setup = ControllerSetup(nominal=vehicle.params, offline=True, model=model,
                            speed_mps=road.speed_mps)
    rows = {}
    for name, ctrl in (("lookahead", LookaheadController(setup)), ("lqg", LqgController(setup))):
        plant = Plant(vehicle, imu_noise="realistic", seed=2)
        trace = controlled_road_test(ctrl, plant, road, LookaheadConfig(), seed=2)
        m = trace_metrics(trace, plant.params, plant.rate_hz)
        rows[name] = rms_rows(m)
        assert max(m["peak_mu"]) < 1.0, name
    ratio = rows["lookahead"] / rows["lqg"]
    assert (ratio[:3] < 1.0).all(), rows  # heave, pitch and roll better
    assert (ratio[3:] <= 1 + TYRE_MARGIN[road_name]).all(), rows
    assert np.mean(ratio) < 0.9  # and gains on the rows on average


def test_lookahead_over_a_lockstep_bus_matches_offline(model: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "run", "--model", str(model), "--controller",
         "lookahead", "--clock", "lockstep", "--roads", "bumpy", "--port",
         str(45100 + os.getpid() % 400), "--out", str(out), "--json", "-"],
        cwd=ROOT, capture_output=True, text=True, timeout=300)  # a hang guard only
    assert proc.returncode == 0, proc.stderr[-2000:]
    bus = json.loads(proc.stdout)["roads"]["bumpy"]["active"]
    plant = json.loads((out / "plant.json").read_text())
    assert plant["frames"]["sent"].get("LOOKAHEAD", 0) > 2 * 2150  # every tick, both tests
    vehicle = resolve_vehicle(None)  # as bench run: the vehicle file's noise, seed 0
    road = make_road("bumpy", wheelbase=vehicle.params.wheelbase)
    setup = ControllerSetup(nominal=vehicle.params, offline=True, model=model,
                            speed_mps=road.speed_mps)
    plant_off = Plant(vehicle, seed=0)
    trace = controlled_road_test(LookaheadController(setup), plant_off, road, LookaheadConfig(),
                                 seed=0)
    offline = trace_metrics(trace, plant_off.params, plant_off.rate_hz)
    assert rms_rows(bus) == pytest.approx(rms_rows(offline), rel=5e-3)
