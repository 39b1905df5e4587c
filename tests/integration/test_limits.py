"""The ladder of limits: the clairvoyant programs bound every causal design, reproducibly.

One set of runs per car (sedan and SUV, bumpy road): the two clairvoyant programs, the
full-state LQR and the product's LQG (identified, short campaign); the sedan adds the preview
LQG. Each causal run is scored on the clairvoyant QP's own objective and on worst / paper.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import pytest

from controller.clairvoyant import qp_model, solve_clairvoyant
from tools.cmd_simulate import LIMITS, build_road, build_vehicle
from tools.limits import CONTROLLERS, LQR_RF, LQR_W, run_limit
from tools.offline import run_controlled

CAUSAL = {"paper_sedan": ("full-state-lqr", "lqg", "preview-lqg"),
          "suv": ("full-state-lqr", "lqg")}


def _args(controller: str) -> argparse.Namespace:
    return argparse.Namespace(rate=500.0, seed=0, imu_noise=None, cg_shift=0.0,
                              method="grey-box", controller=controller, campaign_periods=2,
                              force_limit=5000.0)


@pytest.fixture(scope="module", params=sorted(CAUSAL))
def ladder(request: pytest.FixtureRequest) -> tuple[str, dict[str, dict[str, Any]]]:
    vehicle = build_vehicle(request.param, None)
    road = build_road("bumpy", None, 3.0, vehicle, 500.0, 0)
    runs = {c: run_limit(_args(c), vehicle, road) for c in ("clairvoyant", "clairvoyant-minimax")}
    for c in CAUSAL[request.param]:
        if c in ("lqg", "preview-lqg"):
            runs[c] = run_controlled(vehicle, road, c, rate_hz=500.0, seed=0, imu_noise=None,
                                     cg_shift=0.0, method="grey-box", force_limit=5000.0,
                                     campaign_periods=2)
        else:
            runs[c] = run_limit(_args(c), vehicle, road)
    return request.param, runs


def test_the_bench_knows_every_rung_that_needs_the_truth() -> None:
    assert LIMITS == CONTROLLERS


def test_the_clairvoyant_optimum_is_what_the_plant_does(ladder: tuple[str, dict]) -> None:
    _, runs = ladder
    for c in ("clairvoyant", "clairvoyant-minimax"):
        r = runs[c]
        assert r["design"]["status"] == "Solved"
        assert max(r["metrics"]["peak_mu"]) <= 1.0 + 1e-6, c
        assert max(r["metrics"]["peak_force_n"]) <= 5000.0 + 1e-6, c
    # the QP's optimum (its own model) against the cost of its forces on the plant
    qp = runs["clairvoyant"]
    assert qp["limits"]["objective_cost"] == pytest.approx(qp["design"]["optimum"], rel=1e-4)
    mm = runs["clairvoyant-minimax"]
    assert mm["limits"]["worst_over_paper"] == pytest.approx(mm["design"]["optimum"], rel=1e-3)


def test_no_causal_design_beats_the_bounds_on_their_own_objectives(
        ladder: tuple[str, dict]) -> None:
    car, runs = ladder
    bound_cost = runs["clairvoyant"]["limits"]["objective_cost"]
    bound_worst = runs["clairvoyant-minimax"]["limits"]["worst_over_paper"]
    for c in CAUSAL[car]:
        m = runs[c]["metrics"]
        # within the bounds the programs impose, so the programs cover this trajectory
        assert max(m["peak_mu"]) <= 1.0 and max(m["peak_force_n"]) <= 5000.0 + 1e-9, c
        assert runs[c]["limits"]["objective_cost"] > bound_cost, c
        assert runs[c]["limits"]["worst_over_paper"] > bound_worst, c
    # and each program is best only on its own objective
    assert runs["clairvoyant-minimax"]["limits"]["objective_cost"] > bound_cost
    assert runs["clairvoyant"]["limits"]["worst_over_paper"] > bound_worst


def test_the_clairvoyant_program_is_reproducible_for_a_road_seed() -> None:
    vehicle = build_vehicle("paper_sedan", None)
    model = qp_model(vehicle.params, 1.0 / 500.0)

    def solve(seed: int) -> np.ndarray:
        road = build_road("iso-C", 10.0, 1.5, vehicle, 500.0, seed)
        return solve_clairvoyant(model, road.v, W=LQR_W, Rf=LQR_RF).forces

    first = solve(4)
    assert np.array_equal(first, solve(4))
    assert not np.allclose(first, solve(5))
    assert np.max(np.abs(first)) > 100.0  # it did act


#: The preview LQG may lose at most this fraction of a row to the road-adaptive LQG (whose
#: front-left tyre load on the bumpy road is 3-9 % lower than the preview's, by seed).
PREVIEW_MARGIN = 0.15


def test_preview_beats_the_lqg_on_the_worst_row_and_loses_none_by_the_margin(
        ladder: tuple[str, dict]) -> None:
    car, runs = ladder
    if "preview-lqg" not in runs:
        pytest.skip(f"preview LQG not run on {car}")
    prev, lqg = runs["preview-lqg"]["limits"], runs["lqg"]["limits"]
    assert prev["worst_over_paper"] < lqg["worst_over_paper"]
    assert np.all(np.array(prev["ratios"]) <= (1 + PREVIEW_MARGIN) * np.array(lqg["ratios"]))
