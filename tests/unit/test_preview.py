"""Wheelbase preview: the augmented model is the car on a delayed road; its LQG beats LQG."""

from __future__ import annotations

import time

import numpy as np

from controller.design import (
    DesignWeights,
    Lqg,
    _weights_vectors,
    bumpy_road,
    design_lqg,
    physical_design_model,
    simulate_design,
)
from controller.design_loop import closed_loop, iso_variance, noise_variance, passive_rows
from controller.preview import build_preview_lqg, preview_model
from fullcar import ACTUATOR_RATE_LIMIT, FullCarParams

DT = 1 / 500
NOISE_VAR = np.array([0.0093, 1.38e-3, 1.38e-3]) ** 2
SPEED = 20.0


def test_augmented_model_is_the_car_on_the_delayed_road() -> None:
    m = physical_design_model(FullCarParams(), DT)
    aug = preview_model(m, SPEED, corr_s=1e9)  # alpha ~ 1: r holds the injected front value
    q = bumpy_road(500.0, m.wheelbase, speed=SPEED, right_lag_m=0.0)[:600]
    rng = np.random.default_rng(0)
    F = rng.normal(0, 200, (q.shape[0], 4))
    x, xa = np.zeros(m.n_states), np.zeros(aug.n_states)
    n = m.n_states
    err = 0.0
    for k in range(q.shape[0]):
        xa[n:n + 2] = q[k, :2]  # the front road the augmented model is told
        y = m.C @ x + m.Dq @ q[k] + m.Df @ F[k]
        ya = aug.C @ xa + aug.Df @ F[k]
        err = max(err, float(np.max(np.abs(y - ya))))
        x = m.A @ x + m.Bq @ q[k] + m.Bf @ F[k]
        xa = aug.A @ xa + aug.Bf @ F[k]
    assert err < 1e-9 * max(1.0, float(np.max(np.abs(y))))
    assert np.abs(q[:, 2]).max() > 0.1  # the rear did meet the bump within the window


def test_white_road_model_is_the_car_on_the_delayed_road() -> None:
    m = physical_design_model(FullCarParams(), DT)
    aug = preview_model(m, SPEED)  # white front road: it is the noise input
    q = bumpy_road(500.0, m.wheelbase, speed=SPEED, right_lag_m=0.5)[:600]
    rng = np.random.default_rng(1)
    F = rng.normal(0, 200, (q.shape[0], 4))
    x, xa = np.zeros(m.n_states), np.zeros(aug.n_states)
    err = scale = 0.0
    for k in range(q.shape[0]):
        y = m.C @ x + m.Dq @ q[k] + m.Df @ F[k]
        err = max(err, float(np.max(np.abs(y - (aug.C @ xa + aug.Df @ F[k])))))
        scale = max(scale, float(np.max(np.abs(y))))
        x = m.A @ x + m.Bq @ q[k] + m.Bf @ F[k]
        xa = aug.A @ xa + aug.Bq @ q[k, :2] + aug.Bf @ F[k]
    assert err < 1e-9 * scale
    lag = m.wheelbase / SPEED / DT  # ~67 samples at 20 m/s
    assert aug.n_states == m.n_states + 2 * (int(np.floor(lag)) + 1)
    assert np.abs(q[:, 2]).max() > 0.1


def test_preview_closed_loop_is_stable_and_fast() -> None:
    m = physical_design_model(FullCarParams(), DT)
    w = DesignWeights(mu=0.05)
    W, Rf = _weights_vectors(m, w)
    prev, g1 = build_preview_lqg(m, NOISE_VAR, W, Rf, w, 5000.0, SPEED)
    assert g1.spectral_radius < 1 and np.max(np.abs(prev.kf.error_poles())) < 1
    b = simulate_design(m, prev, bumpy_road(500.0, m.wheelbase, speed=SPEED))
    assert np.all(np.isfinite(b["z"])) and np.abs(b["z"][-100:]).max() < 0.05
    t0 = time.perf_counter()
    for _ in range(200):
        prev.on_measurement(np.zeros(3), np.zeros(4))
    assert (time.perf_counter() - t0) / 200 < 2e-3  # loose: the real figure is in the docs


def _iso_rows(m, lqg: Lqg, speed: float) -> np.ndarray:
    """The 7 ISO C design-road rows at ``speed`` over passive (the car's 15-state twin)."""
    car = m.full or m
    road = closed_loop(car, lqg)
    var = iso_variance(road.A, road.Bq, road.Cr, road.Dr, m.dt, m.wheelbase, speed=speed)
    noise = noise_variance(closed_loop(m, lqg), NOISE_VAR)
    return np.sqrt(var + noise) / passive_rows(car, bumpy_road(500.0, m.wheelbase), speed)[1]


def test_the_default_preview_lqg_holds_the_rough_road_with_a_gain_of_its_own() -> None:
    """Without weights the preview LQG is road-adaptive: a rough-road gain on the same observer
    (found by the ISO C minimax at the design speed) with every ISO C row below passive, where
    the bumpy-road preview gain raises the tyre loads."""
    m = physical_design_model(FullCarParams(), DT)
    lqg, report = design_lqg(m, NOISE_VAR, preview_speed=SPEED,
                             force_rate_limit=ACTUATOR_RATE_LIMIT)
    assert lqg.rough is not None and report.roughness_levels == lqg.rough.levels
    assert report.rough_weights is not None and report.rough_weights != report.weights
    smooth = Lqg(kf=lqg.kf, K=lqg.K, force_limit=lqg.force_limit, H=lqg.H)
    rough = Lqg(kf=lqg.kf, K=lqg.rough.K, force_limit=lqg.force_limit, H=lqg.rough.H)
    on_smooth, on_rough = _iso_rows(m, smooth, SPEED), _iso_rows(m, rough, SPEED)
    assert np.max(on_rough) < 1.0
    assert np.all(on_rough[3:] < on_smooth[3:])  # the tyre loads, which the smooth gain spends
