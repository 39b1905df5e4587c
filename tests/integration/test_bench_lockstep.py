"""Lockstep over the udp bus gives the offline metrics.

Same vehicle, seed (road, IMU noise, multisine phases) and campaign length; the only differences
are the DBC quantisation on the bus (IMU 0.0025 m/s^2 and 4e-5 rad/s, forces 0.25 N, post
velocity 2e-4 m/s). The campaign: the identified parameters and the noise calibration match the
offline campaign's (the quantisation adds ~1 % to the accelerometer's variance). The road test:
passive metrics equal to 1e-9 (the same plant and road, zero force); active metrics within 2 %
of ``bench simulate --model RUN/model.npz`` (the same controller: the weight search of the
default design takes a different path for a model that differs by the quantisation, so the
whole pipeline offline is not the reference for the closed loop).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from _lockstep import LOCKSTEP_PERIODS, LOCKSTEP_SEED, ROOT, LockstepRun

from tools.cmd_simulate import build_road, build_vehicle
from tools.offline import run_controlled

ACTIVE_RTOL = 0.02


def _scalars(m: dict) -> dict[str, float]:
    out = {}
    for k, v in m.items():
        if isinstance(v, dict) or v is None:  # the integrity record rides along
            continue
        if isinstance(v, list):
            out.update({f"{k}[{i}]": float(x) for i, x in enumerate(v)})
        else:
            out[k] = float(v)
    return out


@pytest.mark.bus
def test_lockstep_over_the_bus_matches_offline(lockstep_run: LockstepRun) -> None:
    bus = lockstep_run.summary
    # deterministic only if every tick of the campaign and the road tests waited for its answer
    # (the plant's first idle ticks wait for a controller that is not there yet)
    by_mode = bus["deadline_misses"]["lockstep_timeouts_by_mode"]
    assert set(by_mode) <= {"idle"}, by_mode
    vehicle = build_vehicle(None)
    road = build_road("bumpy", None, None, vehicle, 500.0, LOCKSTEP_SEED)
    off = run_controlled(vehicle, road, "lqg", rate_hz=500.0, seed=LOCKSTEP_SEED,
                         campaign_periods=LOCKSTEP_PERIODS)
    assert bus["campaign_s"] == pytest.approx(off["identification"]["campaign_s"])
    passive_bus = _scalars(bus["roads"]["bumpy"]["passive"])
    for k, v in _scalars(off["passive_metrics"]).items():
        assert passive_bus[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
    with np.load(lockstep_run.folder / "model.npz") as z:
        params = dict(zip(z["param_names"].tolist(), z["param_values"], strict=True))
        variance = z["noise_variance"]
    table = off["identification"]["parameters"]
    for name in ("ms", "kf", "kr", "cf", "cr", "Iy", "Ix"):
        assert params[name] == pytest.approx(table[name][0], rel=5e-3), name
    calib = np.array(off["identification"]["noise_variance"])
    np.testing.assert_allclose(variance, calib, rtol=0.03)
    proc = subprocess.run(
        [sys.executable, "-m", "tools.cli", "simulate", "--model",
         str(lockstep_run.folder / "model.npz"), "--road", "bumpy", "--seed",
         str(LOCKSTEP_SEED), "--json", "-"], cwd=ROOT, capture_output=True, text=True,
        timeout=300)  # a hang guard only
    assert proc.returncode == 0, proc.stderr[-2000:]
    same_model = json.loads(proc.stdout)
    active_bus = _scalars(bus["roads"]["bumpy"]["active"])
    for k, v in _scalars(same_model["metrics"]).items():
        assert active_bus[k] == pytest.approx(v, rel=ACTIVE_RTOL, abs=1e-3), k
    # and the loop really works: much less body acceleration than passive
    assert active_bus["rms_zddot_m"] < 0.5 * passive_bus["rms_zddot_m"]
