"""Balanced truncation (slycot, discrete): DC gain and the 2 * sum(discarded hsv) bound."""

import numpy as np
import pytest

from controller.reduction import balanced_truncation, choose_order, hankel_singular_values
from fullcar import StateSpace


def _random_stable(n: int, seed: int) -> StateSpace:
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    radii = rng.uniform(0.3, 0.97, n)
    A = Q @ np.diag(radii) @ Q.T
    return StateSpace(A, rng.standard_normal((n, 4)), rng.standard_normal((3, n)),
                      rng.standard_normal((3, 4)), 0.002)


def _hinf_error(a: StateSpace, b: StateSpace) -> float:
    f = np.linspace(0.0, 250.0, 2001)
    E = a.frf(f) - b.frf(f)
    return float(max(np.linalg.svd(e, compute_uv=False)[0] for e in E))


@pytest.mark.parametrize("r", [2, 5, 8])
def test_error_bound_and_dc_gain(r: int) -> None:
    ss = _random_stable(12, r)
    red, hsv = balanced_truncation(ss, r)
    assert red.n_states == r
    bound = 2 * hsv[r:].sum()
    assert _hinf_error(ss, red) <= bound * (1 + 1e-6)
    dc = np.linalg.svd(ss.frf(np.array([0.0]))[0] - red.frf(np.array([0.0]))[0],
                       compute_uv=False)[0]
    assert dc <= bound * (1 + 1e-6)
    spa, _ = balanced_truncation(ss, r, method="matchdc")
    assert spa.n_states == r
    assert _hinf_error(ss, spa) <= bound * (1 + 1e-6)


def test_hsv_descending_and_order_criterion() -> None:
    ss = _random_stable(10, 3)
    hsv = hankel_singular_values(ss)
    assert hsv.size == 10 and np.all(np.diff(hsv) <= 0)
    r = choose_order(hsv, tol=0.05 * hsv[0])
    assert 2 * hsv[r:].sum() <= 0.05 * hsv[0] < 2 * hsv[r - 1:].sum()
    red, _ = balanced_truncation(ss, tol=0.05 * hsv[0])
    assert red.n_states == r


def test_scaling_is_undone_and_bound_holds_scaled() -> None:
    ss = _random_stable(10, 4)
    si, so = np.array([1.0, 10.0, 1e-3, 2.0]), np.array([0.5, 3.0, 1e-2])
    red, hsv = balanced_truncation(ss, 4, input_scale=si, output_scale=so)
    scale = lambda m: StateSpace(m.A, m.B * si, m.C / so[:, None], m.D * si / so[:, None], m.dt)  # noqa: E731
    assert _hinf_error(scale(ss), scale(red)) <= 2 * hsv[4:].sum() * (1 + 1e-6)


def test_unstable_part_is_kept() -> None:
    ss = _random_stable(8, 5)
    A = ss.A.copy()
    A = np.block([[A, np.zeros((8, 1))], [np.zeros((1, 8)), np.array([[1.01]])]])
    rng = np.random.default_rng(0)
    un = StateSpace(A, np.vstack([ss.B, rng.standard_normal((1, 4))]),
                    np.hstack([ss.C, rng.standard_normal((3, 1))]), ss.D, ss.dt)
    red, hsv = balanced_truncation(un, 4)
    assert hsv.size == 8
    assert np.any(np.isclose(np.linalg.eigvals(red.A), 1.01))


def test_bad_arguments_raise() -> None:
    ss = _random_stable(6, 6)
    with pytest.raises(ValueError, match="method"):
        balanced_truncation(ss, 2, method="hankel")
    with pytest.raises(ValueError, match="input_scale"):
        balanced_truncation(ss, 2, input_scale=np.ones(3))
