"""LQR: the output cost with its cross term, stability on the identified and the true model."""

from __future__ import annotations

import numpy as np
import pytest

from controller.design import design_lqg, physical_design_model
from controller.lqr import dlqr_gain, output_cost
from fullcar import FullCarParams, continuous_model, discretize_zoh

DT = 1 / 500
NOISE_VAR = np.array([0.0093, 1.38e-3, 1.38e-3]) ** 2


def test_output_cost_equals_the_weighted_outputs() -> None:
    rng = np.random.default_rng(0)
    Cz, Dz = rng.normal(size=(5, 6)), rng.normal(size=(5, 2))
    W, Rf = rng.uniform(0.1, 2, 5), rng.uniform(0.1, 2, 2)
    Q, R, N = output_cost(Cz, Dz, W, Rf)
    x, u = rng.normal(size=6), rng.normal(size=2)
    z = Cz @ x + Dz @ u
    assert np.isclose(z @ (W * z) + u @ (Rf * u), x @ Q @ x + 2 * x @ N @ u + u @ R @ u)


def test_no_stabilising_solution_on_all_15_states() -> None:
    A, B = continuous_model(FullCarParams())
    Ad, Bd = discretize_zoh(A, B, DT)
    with pytest.raises(ValueError):
        dlqr_gain(Ad, Bd[:, 4:], np.eye(15), np.eye(4) * 1e-6)


def lqg_closed_loop(true: FullCarParams, design: FullCarParams) -> np.ndarray:
    """Eigenvalues of plant (true) + LQG (designed on `design`), one-sample delay included;
    those of each gain of a road-adaptive LQG (both share the observer), concatenated."""
    mt, md = physical_design_model(true, DT), physical_design_model(design, DT)
    lqg, _ = design_lqg(md, NOISE_VAR)
    kf = lqg.kf
    n, m = mt.n_states, md.n_states
    # States: true x_k, estimator prior xh_k|k-1, force F_k (one tick of delay).
    # xh_k|k = (I - M C) xh + M (C x + (Df_true - Df) F); xh_k+1|k = A xh_k|k + Bf F;
    # F_k+1 = -K xh_k+1|k
    Mx = kf.M @ mt.C
    Xh = kf.A @ (np.eye(m) - kf.M @ kf.C)
    Ff = kf.A @ kf.M @ (mt.Df - kf.Df) + kf.Bf
    eigs = []
    for K in (lqg.K, *(() if lqg.rough is None else (lqg.rough.K,))):
        big = np.zeros((n + m + 4, n + m + 4))
        big[:n, :n], big[:n, n + m:] = mt.A, mt.Bf
        big[n:n + m, :n], big[n:n + m, n:n + m], big[n:n + m, n + m:] = kf.A @ Mx, Xh, Ff
        big[n + m:] = -K @ big[n:n + m]
        eigs.append(np.linalg.eigvals(big))
    return np.concatenate(eigs)


def test_stable_on_the_true_model() -> None:
    assert np.max(np.abs(lqg_closed_loop(FullCarParams(), FullCarParams()))) < 1


def test_design_on_an_identified_model_is_stable_on_the_true_one() -> None:
    true = FullCarParams(a=1.3, b=1.38, cg_y=0.07, ex=-0.22, ey=-0.07)
    identified = true.replace(ms=2175.0, kf=96500.0, cr=2300.0, Iy=4170.0, ex=-0.219)
    assert np.max(np.abs(lqg_closed_loop(identified, identified))) < 1
    assert np.max(np.abs(lqg_closed_loop(true, identified))) < 1


def test_design_meets_its_peak_mu_target() -> None:
    _, report = design_lqg(physical_design_model(FullCarParams(), DT), NOISE_VAR)
    assert report.peak_mu <= 0.9
    assert report.spectral_radius < 1


@pytest.mark.parametrize("rate_bounds", [False, True])
def test_box_projection_is_the_nearest_admissible_force_in_the_lqr_metric(
        rate_bounds: bool) -> None:
    from controller.design import box_project

    rng = np.random.default_rng(5 if rate_bounds else 4)
    for _ in range(50):
        G = rng.normal(size=(4, 4))
        H = G @ G.T + 0.05 * np.eye(4)
        F = rng.normal(0, 2.0, 4)
        lo, hi = np.full(4, -1.0), np.full(4, 1.0)
        if rate_bounds:  # within a rate step of the last force as well
            prev, step = rng.uniform(-1, 1, 4), rng.uniform(0.05, 0.5)
            P = box_project(F, H, 1.0, prev - step, prev + step)
            lo, hi = np.maximum(prev - step, lo), np.minimum(prev + step, hi)
        else:
            P = box_project(F, H, 1.0)
            inside = np.clip(F, -0.5, 0.5)
            assert np.allclose(box_project(inside, H, 1.0), inside)
        assert np.all(lo - 1e-12 <= P) and np.all(hi + 1e-12 >= P)
        cost = float((P - F) @ H @ (P - F))
        trials = np.clip(P + rng.normal(0, 0.02, (400, 4)), lo, hi)
        d = trials - F
        assert cost <= float(np.min(np.einsum("ij,jk,ik->i", d, H, d))) + 1e-9


def test_left_right_road_correlation_lowers_the_roll_estimate_error_only_as_modelled() -> None:
    from controller.design import TUNED_WEIGHTS, _weights_vectors, build_lqg

    model = physical_design_model(FullCarParams(), DT)
    W, Rf = _weights_vectors(model, TUNED_WEIGHTS)

    def error_var(rho: float) -> np.ndarray:
        lqg, _ = build_lqg(model, NOISE_VAR, W, Rf, 0.3, 5000.0, road_lr_corr=rho)
        P = lqg.kf.P
        return np.diag(model.C @ P @ model.C.T)

    independent, correlated = error_var(0.0), error_var(0.8)
    # Less left/right road difference in the noise model: less roll excitation to explain, so
    # the predicted roll-rate error shrinks far more than the heave one.
    assert correlated[2] < 0.8 * independent[2]
    assert correlated[2] / independent[2] < correlated[0] / independent[0]
    with pytest.raises(ValueError, match="road_lr_corr"):
        build_lqg(model, NOISE_VAR, W, Rf, 0.3, 5000.0, road_lr_corr=1.0)


def test_the_projection_is_ready_before_the_loop_first_saturates() -> None:
    import pickle

    from controller import runtime
    from controller.design import DesignWeights, plain_lqg

    model = physical_design_model(FullCarParams(), DT)
    runtime._SUBSET_INVERSES.clear()
    lqg = plain_lqg(model, np.array([0.0093, 1.38e-3, 1.38e-3]) ** 2, DesignWeights(), 5000.0)
    assert lqg.H is not None
    key = np.ascontiguousarray(lqg.H).tobytes()
    assert key in runtime._SUBSET_INVERSES
    runtime._SUBSET_INVERSES.clear()  # as in a process that got the LQG pickled
    copy = pickle.loads(pickle.dumps(lqg))
    copy.reset()  # what engaging it does
    assert key in runtime._SUBSET_INVERSES
