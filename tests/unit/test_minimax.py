"""The minimax weight search: its closed-loop algebra, its constraints, its reproducibility."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.design import (
    DesignWeights,
    design_lqg,
    physical_design_model,
    plain_lqg,
    simulate_design,
)
from controller.design_loop import (
    closed_loop,
    force_step_variance,
    frequency_response,
    noise_variance,
    row_matrices,
)
from controller.minimax import (
    ISO_MARGIN,
    PEAK_MU_BAND,
    MinimaxSearch,
    minimax_weights,
    rough_start,
)
from fullcar import FullCarParams

DT = 1 / 500
#: The realistic IMU's white noise (accelerometer m/s^2, gyros rad/s), as calibrated.
NOISE_VAR = np.array([0.0093, 1.38e-3, 1.38e-3]) ** 2


@pytest.fixture(scope="module")
def model():
    return physical_design_model(FullCarParams(), DT)


@pytest.fixture(scope="module")
def search_result(model):
    lqgs = []

    def build(w: DesignWeights):
        lqgs.append(plain_lqg(model, NOISE_VAR, w))
        return lqgs[-1]

    return minimax_weights(model, NOISE_VAR, build), len(lqgs)


def test_the_linear_closed_loop_is_the_simulated_one(model) -> None:
    lqg = plain_lqg(model, NOISE_VAR, DesignWeights())
    rng = np.random.default_rng(3)
    q = rng.normal(scale=0.01, size=(400, 4))  # small: no saturation
    sim = simulate_design(model, lqg, q)
    loop = closed_loop(model, lqg)
    xc = np.zeros(loop.A.shape[0])
    rows = np.empty((q.shape[0], 7))
    for k in range(q.shape[0]):
        rows[k] = loop.Cr @ xc + loop.Dr @ q[k]
        xc = loop.A @ xc + loop.Bq @ q[k]
    eta = model.index("eta")
    want = np.column_stack([sim["y"][:, :1], sim["z"][:, 1:3], sim["z"][:, eta]])
    assert np.max(np.abs(sim["F"])) < lqg.force_limit
    np.testing.assert_allclose(rows, want, atol=1e-9 * np.max(np.abs(want)))


def test_the_noise_share_is_the_sample_variance_of_a_noisy_run(model) -> None:
    lqg = plain_lqg(model, NOISE_VAR, DesignWeights())
    loop = closed_loop(model, lqg)
    rng = np.random.default_rng(4)
    n = 60_000
    v = rng.normal(size=(n, 3)) * np.sqrt(NOISE_VAR)
    xc = np.zeros(loop.A.shape[0])
    rows = np.empty((n, 7))
    forces = np.empty((n, 4))
    for k in range(n):
        rows[k] = loop.Cr @ xc
        forces[k] = xc[-4:]
        xc = loop.A @ xc + loop.Bv @ v[k]
    sample = np.var(rows[5000:], axis=0)
    np.testing.assert_allclose(sample, noise_variance(loop, NOISE_VAR), rtol=0.08)
    # the force change per tick: road-free loop (no road input) for the road's share
    quiet = replace(loop, Bq=np.zeros_like(loop.Bq))
    steps = np.diff(forces, axis=0)[5000:]
    np.testing.assert_allclose(np.var(steps, axis=0),
                               force_step_variance(quiet, loop, NOISE_VAR, DT, 2.68), rtol=0.08)


def test_the_frequency_response_is_the_resolvent_s_also_for_a_delay_line() -> None:
    """Schur form against a dense solve at every frequency, with a shift block (a delay line:
    one eigenvalue 0 of multiplicity 40, defective) beside a random stable block."""
    rng = np.random.default_rng(3)
    n = 60
    A = np.zeros((n, n))
    A[:20, :20] = rng.normal(size=(20, 20)) / np.sqrt(20) * 0.8
    A[20:, 20:] = np.diag(np.ones(39), -1)
    A[:20, -1] = rng.normal(size=20)  # the line's end feeds the car
    B, C = rng.normal(size=(n, 4)), rng.normal(size=(7, n))
    z = np.exp(2j * np.pi * np.geomspace(0.5, 40.0, 50) / 500.0)
    dense = C @ np.linalg.solve(z[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (50, n, 4)))
    np.testing.assert_allclose(frequency_response(A, B, C, z), dense, rtol=1e-9,
                               atol=1e-9 * np.abs(dense).max())


def test_rows_of_the_passive_car_are_one(model) -> None:
    search = MinimaxSearch(model, NOISE_VAR, None)
    Cx, Df, Dq = row_matrices(model)
    assert Cx.shape == (7, model.n_states) and Df.shape == Dq.shape == (7, 4)
    assert np.all(search.passive_bumpy > 0) and np.all(search.passive_iso > 0)


def test_the_search_meets_its_constraints_and_improves_on_its_start(model, search_result
                                                                   ) -> None:
    found, designs = search_result
    assert PEAK_MU_BAND[0] <= found.peak_mu <= PEAK_MU_BAND[1]
    assert np.max(found.iso) <= ISO_MARGIN
    assert found.evaluations == designs
    start = MinimaxSearch(model, NOISE_VAR, lambda w: plain_lqg(model, NOISE_VAR, w))
    _, bumpy0, iso0, peak0, slew0 = start.fit_rattle(DesignWeights())
    assert found.score < start.score(bumpy0, iso0, peak0, slew0)


def test_the_search_is_reproducible(model, search_result) -> None:
    found, _ = search_result
    again = minimax_weights(model, NOISE_VAR, lambda w: plain_lqg(model, NOISE_VAR, w))
    assert again.weights == found.weights
    np.testing.assert_array_equal(again.bumpy, found.bumpy)


def test_the_iso_objective_lowers_the_worst_iso_row(model) -> None:
    build = lambda w: plain_lqg(model, NOISE_VAR, w)  # noqa: E731
    free = minimax_weights(model, NOISE_VAR, build, iso_margin=None, max_evaluations=12)
    rough = minimax_weights(model, NOISE_VAR, build, start=rough_start(free.weights),
                            max_evaluations=12, iso_margin=None, observer=False, road="iso-C")
    assert rough.score == pytest.approx(np.max(rough.iso))
    assert np.max(rough.iso) < np.max(free.iso)
    assert rough.peak_mu <= PEAK_MU_BAND[1]
    # the observer is not searched: both gains can share one state estimate
    assert (rough.weights.road_std, rough.weights.road_lr_corr) == (
        free.weights.road_std, free.weights.road_lr_corr)


def test_the_default_design_is_road_adaptive(model) -> None:
    lqg, report = design_lqg(model, NOISE_VAR)
    assert lqg.rough is not None and report.roughness_levels == lqg.rough.levels
    assert report.rough_weights is not None
    assert PEAK_MU_BAND[0] <= report.peak_mu <= PEAK_MU_BAND[1]
    # both gains stabilise the design model with the shared observer
    for K in (lqg.K, lqg.rough.K):
        assert np.max(np.abs(np.linalg.eigvals(model.A - model.Bf @ K))) < 1
