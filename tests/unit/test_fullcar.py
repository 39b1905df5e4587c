"""The linear model against physics assembled independently of fullcar.continuous_model."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import fullcar
from fullcar import FullCarParams

P = FullCarParams()


def second_order(p: FullCarParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """M, C, K over q = [zs, theta, phi, z1..z4] from the energy (not from A)."""
    wl, wr = p.w_left, p.w_right
    pos = [(p.a, wl), (p.a, -wr), (-p.b, wl), (-p.b, -wr)]
    k = [p.kf, p.kf, p.kr, p.kr]
    c = [p.cf, p.cf, p.cr, p.cr]
    M = np.diag([p.ms, p.Iy, p.Ix, p.mf, p.mf, p.mr, p.mr])
    K = np.zeros((7, 7))
    C = np.zeros((7, 7))
    for i, (X, Y) in enumerate(pos):
        g = np.zeros(7)  # suspension deflection = zs - X theta + Y phi - z_i
        g[0], g[1], g[2], g[3 + i] = 1.0, -X, Y, -1.0
        K += k[i] * np.outer(g, g)
        C += c[i] * np.outer(g, g)
        K[3 + i, 3 + i] += p.kt
    return M, C, K


def modes(p: FullCarParams) -> tuple[np.ndarray, np.ndarray]:
    M, C, K = second_order(p)
    Minv = np.linalg.inv(M)
    Acomp = np.block([[np.zeros((7, 7)), np.eye(7)], [-Minv @ K, -Minv @ C]])
    lam = np.linalg.eigvals(Acomp)
    lam = lam[lam.imag > 0]
    order = np.argsort(np.abs(lam))
    lam = lam[order]
    return np.abs(lam) / (2 * np.pi), -lam.real / np.abs(lam)


def test_natural_frequencies_table1() -> None:
    f, zeta = modes(P)
    expected = [1.29, 1.75, 1.84, 9.40, 9.42, 10.23, 10.24]
    np.testing.assert_allclose(f, expected, atol=0.006)
    assert zeta[0] == pytest.approx(0.14, abs=0.006)  # bounce/pitch 1.29 Hz
    assert zeta[1] == pytest.approx(0.13, abs=0.006)  # roll
    assert zeta[2] == pytest.approx(0.095, abs=0.006)


def test_state_space_has_the_same_modes_plus_warp_zero() -> None:
    A, _ = fullcar.continuous_model(P)
    lam = np.linalg.eigvals(A)
    zero = np.abs(lam) < 1e-9
    assert zero.sum() == 1
    osc = lam[lam.imag > 1e-9]
    f = np.sort(np.abs(osc)) / (2 * np.pi)
    np.testing.assert_allclose(f, modes(P)[0], rtol=1e-9)


def test_passive_stable_and_dissipative() -> None:
    A, _ = fullcar.continuous_model(P)
    lam = np.linalg.eigvals(A)
    nonzero = lam[np.abs(lam) > 1e-9]
    assert np.all(nonzero.real < -0.1)
    # Energy E = x' W x / 2 (springs, tyres, body and wheel kinetic): dE/dt <= 0.
    W = np.diag([P.kf, P.kf, P.kr, P.kr, *[P.kt] * 4, P.ms, P.Iy, P.Ix, P.mf, P.mf, P.mr, P.mr])
    S = A.T @ W + W @ A
    ev = np.linalg.eigvalsh(0.5 * (S + S.T))
    assert ev.max() < 1e-6 * np.abs(ev).max()
    assert ev.min() < -1.0  # the dampers do dissipate


def test_warp_integrates_road_warp_uncontrollable_unobservable() -> None:
    A, B = fullcar.continuous_model(P)
    w = fullcar.WARP_ROW
    np.testing.assert_allclose(w @ A, 0.0, atol=1e-9)
    np.testing.assert_allclose(w @ B[:, :4], [-1, 1, 1, -1], atol=1e-12)
    np.testing.assert_allclose(w @ B[:, 4:], 0.0, atol=1e-12)
    C, _ = fullcar.imu_output(P)
    r = fullcar.warp_right_vector(P)
    np.testing.assert_allclose(A @ r, 0.0, atol=1e-9)
    np.testing.assert_allclose(C @ r, 0.0, atol=1e-12)
    # Ranks by the PBH test at every eigenvalue: only the warp (lambda = 0) loses rank.
    for lam in np.linalg.eigvals(A):
        M = A - lam * np.eye(15)
        deficient = abs(lam) < 1e-9
        assert _rank(np.hstack([M, B[:, 4:]])) == (14 if deficient else 15)
        assert _rank(np.vstack([M, C])) == (14 if deficient else 15)
        assert _rank(np.hstack([M, B])) == 15  # the road does move it
    Az, Bz, V = fullcar.warp_free(A, B, P)
    assert Bz.shape == (14, 8) and V.shape == (15, 14)
    assert Az.shape == (14, 14) and np.all(np.linalg.eigvals(Az).real < -0.1)


def _rank(M: np.ndarray) -> int:
    sv = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(sv > 1e-9 * sv[0]))


def _response(p: FullCarParams, q_of_t, t_end: float = 30.0, dt: float = 0.002) -> np.ndarray:
    A, B = fullcar.continuous_model(p)
    Ad, Bd = fullcar.discretize_zoh(A, B, dt)
    x = np.zeros(15)
    for k in range(int(t_end / dt)):
        u = np.concatenate([q_of_t(k * dt), np.zeros(4)])
        x = Ad @ x + Bd @ u
    return x


@pytest.mark.parametrize("pattern", ["uniform", "planar"])
def test_zero_steady_state_for_constant_road_height(pattern: str) -> None:
    T = fullcar.corner_matrix(P)
    heights = np.full(4, 0.05) if pattern == "uniform" else T @ np.array([0.03, 0.01, -0.02])

    def q(t: float) -> np.ndarray:  # ramp to the height over 0.2 s, then hold it
        return heights / 0.2 if t < 0.2 else np.zeros(4)

    x = _response(P, q)
    np.testing.assert_allclose(x, 0.0, atol=1e-8)


def _mirror(v: np.ndarray) -> np.ndarray:
    return v[..., [1, 0, 3, 2]]


def test_left_right_mirror_symmetry() -> None:
    A, B = fullcar.continuous_model(P)
    Cb, Db = fullcar.body_acceleration_output(P)
    rng = np.random.default_rng(1)
    Ad, Bd = fullcar.discretize_zoh(A, B, 0.002)
    U = rng.standard_normal((400, 8)) * np.r_[[0.1] * 4, [300.0] * 4]
    Um = np.hstack([_mirror(U[:, :4]), _mirror(U[:, 4:])])
    x, xm = np.zeros(15), np.zeros(15)
    for k in range(U.shape[0]):
        y, ym = Cb @ x + Db @ U[k], Cb @ xm + Db @ Um[k]
        np.testing.assert_allclose(ym, y * [1, 1, -1], atol=1e-9)
        np.testing.assert_allclose(_mirror(xm[0:4]), x[0:4], atol=1e-12)
        np.testing.assert_allclose(_mirror(xm[11:15]), x[11:15], atol=1e-10)
        x, xm = Ad @ x + Bd @ U[k], Ad @ xm + Bd @ Um[k]
    assert np.abs(x[10]) > 1e-4  # roll did happen


def test_lateral_cg_offset_geometry() -> None:
    p = P.replace(cg_y=0.1)
    T = fullcar.corner_matrix(p)
    np.testing.assert_allclose(T[:, 2], [P.w - 0.1, -(P.w + 0.1), P.w - 0.1, -(P.w + 0.1)])
    loads = np.array(p.static_wheel_loads())
    assert loads.sum() == pytest.approx(9.81 * (P.ms + 2 * P.mf + 2 * P.mr))
    # Moment balance of the sprung load about the CG, front axle.
    sprung = loads[:2] - 9.81 * P.mf
    assert sprung[0] * p.w_left == pytest.approx(sprung[1] * p.w_right)
    assert loads[0] > loads[1]
    np.testing.assert_allclose(FullCarParams().static_wheel_loads(), P.static_wheel_loads())
    f, _ = modes(p)  # independent assembly uses the same per-side arms
    A, _ = fullcar.continuous_model(p)
    lam = np.linalg.eigvals(A)
    osc = np.sort(np.abs(lam[lam.imag > 1e-9])) / (2 * np.pi)
    np.testing.assert_allclose(osc, f, rtol=1e-9)
    with pytest.raises(ValueError, match="cg_y"):
        P.replace(cg_y=P.w)


def test_zoh_is_exact_expm() -> None:
    A, B = fullcar.continuous_model(P)
    Ad, Bd = fullcar.discretize_zoh(A, B, 0.002)
    np.testing.assert_allclose(Ad, scipy.linalg.expm(A * 0.002), atol=1e-12)
    # Bd = A^-1 (Ad - I) B on the part A can invert: check Ad Bd consistency by a half step.
    Ah, Bh = fullcar.discretize_zoh(A, B, 0.001)
    np.testing.assert_allclose(Bd, Ah @ Bh + Bh, atol=1e-12)
    with pytest.raises(ValueError, match="dt"):
        fullcar.discretize_zoh(A, B, 0.0)
