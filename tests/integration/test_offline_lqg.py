"""End to end, offline: campaign, grey-box fit, LQG, road test beside passive and oracle."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from sim.roads import Road
from sim.vehicle import VehicleParams
from tools import offline
from tools.cmd_simulate import build_road, build_vehicle


def args(**kw: object) -> argparse.Namespace:
    base = dict(rate=500.0, seed=3, imu_noise=None, cg_shift=0.0, method="grey-box",
                controller="lqg", campaign_periods=2)
    base.update(kw)
    return argparse.Namespace(**base)


def run_controlled(a: argparse.Namespace, vehicle: VehicleParams, road: Road) -> dict:
    return offline.run_controlled(vehicle, road, a.controller, rate_hz=a.rate, seed=a.seed,
                                  imu_noise=a.imu_noise, cg_shift=a.cg_shift, method=a.method,
                                  campaign_periods=a.campaign_periods)


@pytest.fixture(scope="module")
def bumpy() -> dict:
    a = args()
    vehicle = build_vehicle(None, None)
    road = build_road("bumpy", None, None, vehicle, a.rate, a.seed)
    return run_controlled(a, vehicle, road)


def test_reduces_body_acceleration_vs_passive(bumpy: dict) -> None:
    act, pas = bumpy["metrics"], bumpy["passive_metrics"]
    for key in ("rms_zddot_m", "rms_thetaddot", "rms_phiddot"):
        assert act[key] < 0.7 * pas[key], key
    assert max(act["peak_mu"]) < 1.0
    assert max(act["peak_force_n"]) <= 5000.0 + 1e-9


def test_near_the_oracle_and_well_identified(bumpy: dict) -> None:
    act, orc = bumpy["metrics"], bumpy["oracle_metrics"]
    for key in ("rms_zddot_m", "rms_thetaddot", "rms_phiddot"):
        assert abs(act[key] / orc[key] - 1) < 0.05, key
    assert np.allclose(act["rms_eta"], orc["rms_eta"], rtol=0.05)
    ident = bumpy["identification"]
    assert ident["method"] == "grey-box" and ident["order"] == 14
    assert min(ident["fit_percent"]) > 97
    assert min(ident["observer_accuracy_percent"]) > 90
    assert abs(ident["parameters"]["ms"][0] / 2160.0 - 1) < 0.02
    assert ident["campaign_s"] < 60


def test_is_deterministic_for_a_seed(bumpy: dict) -> None:
    a = args()
    vehicle = build_vehicle(None, None)
    again = run_controlled(a, vehicle, build_road("bumpy", None, None, vehicle, a.rate, a.seed))
    assert again["metrics"] == bumpy["metrics"]


def test_black_box_route_keeps_peak_mu_below_one_on_the_sedan_bumpy_road() -> None:
    a = args(method="black-box", seed=0, imu_noise="realistic", campaign_periods=None)
    vehicle = build_vehicle("paper_sedan", None)
    out = run_controlled(a, vehicle, build_road("bumpy", None, None, vehicle, a.rate, a.seed))
    assert max(out["metrics"]["peak_mu"]) < 1.0
    assert out["design"]["design_peak_mu"] <= 0.85
    assert out["metrics"]["rms_zddot_m"] < out["passive_metrics"]["rms_zddot_m"]
