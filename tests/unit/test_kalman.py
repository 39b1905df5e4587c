"""Steady-state Kalman filter: gains, convergence from a wrong initial state."""

from __future__ import annotations

import control
import numpy as np
import pytest

from controller.design import physical_design_model
from controller.kalman import design_kalman, road_velocity_variance
from fullcar import FullCarParams

DT = 1 / 500
NOISE = np.array([0.0093, 1.38e-3, 1.38e-3])


def filt():
    m = physical_design_model(FullCarParams(), DT)
    kf = design_kalman(m.A, m.Bf, m.Bq, m.C, m.Df, 0.09 * np.eye(4), NOISE**2)
    return m, kf


def test_filter_gain_is_the_predictor_gain_without_A() -> None:
    m, kf = filt()
    L, _, _ = control.dlqe(m.A, m.Bq, m.C, 0.09 * np.eye(4), np.diag(NOISE**2))
    assert np.allclose(kf.L, L)
    assert np.allclose(kf.A @ kf.M, L, atol=1e-9 * np.abs(L).max())
    assert np.max(np.abs(kf.error_poles())) < 1


def test_converges_from_a_wrong_initial_state() -> None:
    m, kf = filt()
    rng = np.random.default_rng(3)
    n = 3000
    x = rng.normal(0, 0.01, m.n_states) * 0  # truth starts at rest ...
    xh = rng.normal(0, 1.0, m.n_states) * np.abs(np.linalg.pinv(m.C)).sum(1)  # ... estimate far off
    q = rng.normal(0, 0.3, (n, 4))
    F = rng.normal(0, 300, (n, 4))
    err = np.empty(n)
    for k in range(n):
        y = m.C @ x + m.Dq @ q[k] + m.Df @ F[k] + NOISE * rng.standard_normal(3)
        xp = kf.update(xh, y, F[k])
        err[k] = np.linalg.norm(kf.output(xp, F[k]) - (m.C @ x + m.Df @ F[k]))
        xh = kf.predict(xp, F[k])
        x = m.A @ x + m.Bq @ q[k] + m.Bf @ F[k]
    assert err[:5].mean() > 20 * err[-500:].mean()
    assert err[-500:].mean() < 3 * np.linalg.norm(NOISE)


def test_road_velocity_variance_of_iso_c() -> None:
    v = road_velocity_variance(256e-6, 10.0, 500.0)
    assert 0.2 < v < 0.3  # (2 pi 0.1)^2 * 256e-6 * 10 * 250


def test_road_state_model_is_the_car_on_a_held_road() -> None:
    from controller.design_model import physical_design_model, road_state_model
    from fullcar import FullCarParams

    m = physical_design_model(FullCarParams(), 1 / 500)
    aug = road_state_model(m, corr_s=1e12)  # alpha ~ 1: the road state holds its value
    rng = np.random.default_rng(2)
    x, xa = np.zeros(m.n_states), np.zeros(aug.n_states)
    err = 0.0
    for _ in range(300):
        q = rng.normal(0, 0.1, 4)
        F = rng.normal(0, 300, 4)
        xa[m.n_states:] = q
        err = max(err, float(np.max(np.abs((m.C @ x + m.Dq @ q + m.Df @ F)
                                           - (aug.C @ xa + aug.Df @ F)))))
        x = m.A @ x + m.Bq @ q + m.Bf @ F
        xa = aug.A @ xa + aug.Bf @ F
    assert err < 1e-9
    with pytest.raises(ValueError, match="correlation"):
        road_state_model(m, corr_s=0.0)
