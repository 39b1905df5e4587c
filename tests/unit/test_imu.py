"""IMU: gravity as a real accelerometer sees it, lever arms against finite differences, noise."""

from __future__ import annotations

import numpy as np
import pytest

from sim.imu import Imu, noise_sigma, truth
from sim.plant import Plant
from sim.roads import bumpy_road
from sim.vehicle import VehicleParams, default_vehicle


def test_noise_profiles_per_sample() -> None:
    sa, sg = noise_sigma("realistic", 500.0)
    assert sa == pytest.approx(0.0093, rel=0.01)
    assert sg == pytest.approx(1.38e-3, rel=0.01)
    sa, sg = noise_sigma("paper", 500.0)
    assert sa == pytest.approx(0.05) and sg == pytest.approx(7.1e-5)
    sa2, sg2 = noise_sigma("paper", 2000.0)
    assert sa2 == pytest.approx(2 * sa) and sg2 == pytest.approx(2 * sg)
    assert noise_sigma("none", 500.0) == (0.0, 0.0)
    with pytest.raises(ValueError, match="loud"):
        noise_sigma("loud", 500.0)


def test_rest_and_tilt_gravity() -> None:
    y = truth([0, 0, 0], [0, 0, 0], [0, 0, 0])[0]
    np.testing.assert_allclose(y, [0, 0, 9.81, 0, 0, 0], atol=1e-12)
    th, ph = 0.1, -0.05
    y = truth([0, th, ph], [0, 0, 0], [0, 0, 0])[0]
    assert y[0] == pytest.approx(-9.81 * np.sin(th))  # nose down: gravity reaction points aft
    assert y[1] == pytest.approx(9.81 * np.sin(ph) * np.cos(th))
    assert np.linalg.norm(y[:3]) == pytest.approx(9.81)


def _pose(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An analytic body motion (heave, pitch, roll) with its derivatives."""
    w = np.array([2 * np.pi * 1.3, 2 * np.pi * 1.8, 2 * np.pi * 1.7])
    amp = np.array([0.05, 0.04, 0.06])
    ph0 = np.array([0.3, 1.1, -0.4])
    arg = np.outer(t, w) + ph0
    return amp * np.sin(arg), amp * w * np.cos(arg), -amp * w**2 * np.sin(arg)


def _rot(th: float, ph: float) -> np.ndarray:
    ry = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    rx = np.array([[1, 0, 0], [0, np.cos(ph), -np.sin(ph)], [0, np.sin(ph), np.cos(ph)]])
    return ry @ rx


def test_lever_arm_terms_match_finite_differences() -> None:
    r = np.array([0.8, -0.4, 0.3])
    h = 1e-4
    for t0 in (0.0, 0.37, 1.21):
        t = t0 + np.array([-h, 0.0, h])
        P, V, A = _pose(t)
        pos = [np.array([0, 0, P[i, 0]]) + _rot(P[i, 1], P[i, 2]) @ r for i in range(3)]
        acc_world = (pos[2] - 2 * pos[1] + pos[0]) / h**2
        R = _rot(P[1, 1], P[1, 2])
        f_expected = R.T @ (acc_world + np.array([0, 0, 9.81]))
        dR = (_rot(P[2, 1], P[2, 2]) - _rot(P[0, 1], P[0, 2])) / (2 * h)
        W = R.T @ dR  # skew(omega_body)
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        y = truth(P[1], V[1], A[1], r)[0]
        np.testing.assert_allclose(y[:3], f_expected, atol=2e-4)
        np.testing.assert_allclose(y[3:], omega, atol=1e-7)
        # The lever-arm part is not negligible here, so the test has teeth.
        y_cg = truth(P[1], V[1], A[1], (0, 0, 0))[0]
        assert np.abs(y[:3] - y_cg[:3]).max() > 0.02


def test_imu_at_cg_without_noise_equals_model_outputs() -> None:
    v = default_vehicle()
    quiet = VehicleParams(v.name, v.params, "none", (0.0,) * 6)
    plant = Plant(quiet)
    road = bumpy_road(wheelbase=v.params.wheelbase)
    tr = plant.run(road.v)
    np.testing.assert_array_equal(tr.imu, tr.imu_truth)
    acc = tr.acc_cg
    scale = np.abs(acc[:, 0]).max()
    # az - g = zs'' up to the second-order attitude term (g + zs'') (cos th cos ph - 1)
    ang2 = float(np.max(tr.pose[:, 1] ** 2 + tr.pose[:, 2] ** 2))
    second = 0.5 * ang2 * (9.81 + scale)
    assert 0.0 < second < 0.02 * scale
    np.testing.assert_allclose(tr.imu[:, 2] - 9.81, acc[:, 0], atol=second)
    np.testing.assert_allclose(tr.imu[:, 2] - 9.81, tr.az_imu, atol=second)
    np.testing.assert_allclose(tr.imu[:, 4], tr.x[:, 9], atol=1e-3 * np.abs(tr.x[:, 9]).max())
    np.testing.assert_allclose(tr.imu[:, 3], tr.x[:, 10], atol=1e-12)
    # With gravity off and small angles the match is to first order exact.
    g0 = truth(tr.pose, tr.x[:, 8:11], acc, (0, 0, 0), g=0.0)
    np.testing.assert_allclose(g0[:, 2], acc[:, 0], atol=1e-3 * scale)


def test_noise_statistics_bias_and_seed() -> None:
    bias = (0.1, -0.2, 0.3, 0.01, -0.02, 0.03)
    imu = Imu((0, 0, 0), 500.0, "realistic", bias, seed=7)
    n = 20000
    z = np.zeros((n, 3))
    y = imu.measure(z, z, z)
    err = y - truth(z, z, z)
    assert np.all(np.abs(err.mean(axis=0) - bias) < 5 * imu.sigma / np.sqrt(n))
    np.testing.assert_allclose(err.std(axis=0), imu.sigma, rtol=0.03)
    imu.reset()
    np.testing.assert_array_equal(imu.measure(z, z, z), y)
    other = Imu((0, 0, 0), 500.0, "realistic", bias, seed=8).measure(z, z, z)
    assert not np.array_equal(other, y)


def test_truth_sample_equals_vectorised_truth() -> None:
    from sim.imu import truth, truth_sample

    rng = np.random.default_rng(7)
    r = (0.3, -0.2, 0.15)
    for _ in range(20):
        pose, rates, accels = rng.normal(0, 0.1, 3), rng.normal(0, 0.5, 3), rng.normal(0, 3, 3)
        assert np.allclose(truth_sample(pose, rates, accels, r), truth(pose, rates, accels, r)[0],
                           rtol=1e-12, atol=1e-12)
