"""Plant: exact ZOH against the continuous response, the tick timeline, batch = per tick."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

import fullcar
from sim.plant import Plant, simulate_passive
from sim.roads import bumpy_road
from sim.vehicle import VehicleParams, default_vehicle

V = default_vehicle()


def test_zoh_step_matches_continuous_response_at_sample_instants() -> None:
    plant = Plant(V, rate_hz=200.0)
    n = 400
    F = np.zeros((n, 4))
    F[:, 0] = 500.0  # a force step at FL
    Q = np.zeros((n, 4))
    Q[:, 3] = 0.05  # and a road velocity step at RR
    tr = plant.run(Q, F)
    A, B = fullcar.continuous_model(plant.params)
    u = np.r_[Q[0], F[0]]
    t = tr.t
    # x(t) = int_0^t e^{A s} ds B u, by the augmented matrix exponential at each instant.
    for k in (1, 7, 50, 399):
        M = np.zeros((23, 23))
        M[:15, :15], M[:15, 15:] = A * t[k], (B * t[k])
        x = scipy.linalg.expm(M)[:15, 15:] @ u
        np.testing.assert_allclose(tr.x[k], x, rtol=1e-9, atol=1e-12)
    # And scipy's continuous lsim of the body acceleration output agrees (interpolation 'zoh').
    Cb, Db = fullcar.body_acceleration_output(plant.params)
    sys = scipy.signal.StateSpace(A, B, Cb, Db)
    _, y, _ = scipy.signal.lsim(sys, np.hstack([Q, F]), t, interp=False)
    np.testing.assert_allclose(tr.acc_cg, y, atol=1e-6 * np.abs(y).max())


def test_tick_timeline_and_batch_equivalence() -> None:
    road = bumpy_road(duration=1.0, wheelbase=V.params.wheelbase)
    rng = np.random.default_rng(2)
    F = rng.normal(0, 200, road.v.shape)
    a = Plant(V, seed=4)
    ys = [a.tick(road.v[k], F[k]) for k in range(road.v.shape[0])]
    ta = a.trace()
    b = Plant(V, seed=4)
    tb = b.run(road.v, F)
    np.testing.assert_allclose(np.array(ys), tb.imu, atol=1e-12)
    np.testing.assert_allclose(ta.x, tb.x, atol=1e-12)
    np.testing.assert_allclose(ta.acc_cg, tb.acc_cg, atol=1e-9)
    np.testing.assert_allclose(b.state, a.state, atol=1e-12)
    # Sample 0 sees x_0 = 0 and F_0 through D only; x_1 is the first moved state.
    c = Plant(VehicleParams("q", V.params, "none", (0.0,) * 6))
    y0 = c.tick(np.zeros(4), [1000.0, 1000.0, 1000.0, 1000.0])
    assert y0[2] - 9.81 == pytest.approx(4000.0 / V.params.ms)
    assert np.all(c.trace().x[0] == 0.0) and np.any(c.state != 0.0)
    c.reset()
    assert c.k == 0 and c.trace().x.shape == (0, 15)


def test_road_heights_tracked_exactly_and_pose_consistent() -> None:
    road = bumpy_road(wheelbase=V.params.wheelbase)
    tr = simulate_passive(V, road.v)
    np.testing.assert_allclose(tr.road, road.z - road.z[0], atol=1e-12)
    # Body corners = road + tyre + suspension deflection = T [zs, theta, phi] (rigid body).
    T = fullcar.corner_matrix(V.params)
    corners = tr.road + tr.tyre_defl + tr.susp_defl
    np.testing.assert_allclose(corners, tr.pose @ T.T, atol=1e-10)


def test_cg_shift_changes_truth_not_the_file() -> None:
    road = bumpy_road(wheelbase=V.params.wheelbase)
    base = Plant(V)
    shifted = Plant(V, cg_shift=0.2)
    assert shifted.params.a == pytest.approx(0.8 * V.params.a)
    assert shifted.params.ex == pytest.approx(-0.2 * V.params.a)
    assert shifted.nominal is V
    t0, t1 = base.run(road.v), shifted.run(road.v)
    assert not np.allclose(t0.acc_cg, t1.acc_cg)
    # The IMU, now off the true CG, sees lever-arm terms: its az differs from zs''.
    assert np.abs(t1.az_imu - t1.acc_cg[:, 0]).max() > 0.05
    np.testing.assert_allclose(t0.az_imu, t0.acc_cg[:, 0])


def test_bad_inputs() -> None:
    p = Plant(V)
    with pytest.raises(ValueError, match="q"):
        p.tick([0.0, 0.0], np.zeros(4))
    with pytest.raises(ValueError, match="forces"):
        p.tick(np.zeros(4), [0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="rate"):
        Plant(V, rate_hz=0.0)
    with pytest.raises(ValueError, match="shape"):
        p.run(np.zeros((10, 3)))


def test_record_off_keeps_the_trace_and_the_outputs() -> None:
    """A node idling between road tests turns recording off: same outputs, no trace growth."""
    a, b = Plant(default_vehicle(), seed=3), Plant(default_vehicle(), seed=3)
    rng = np.random.default_rng(2)
    q, f = rng.normal(0, 0.1, (50, 4)), rng.normal(0, 100, (50, 4))
    b.record = False
    ya = [a.tick(q[i], f[i]) for i in range(50)]
    yb = [b.tick(q[i], f[i]) for i in range(50)]
    np.testing.assert_array_equal(ya, yb)
    assert a.trace().t.shape == (50,) and b.trace().t.shape == (0,)
    b.record = True
    b.tick(q[0], f[0])
    assert b.trace().t.shape == (1,) and b.trace().t[0] == pytest.approx(50 * b.dt)


def test_a_trace_handed_out_keeps_its_rows() -> None:
    """trace() gives views of the record (no copy at a road test's end): later ticks, a reset
    and a new road test leave it as it was; growing past reserve() or 1,024 rows loses none."""
    rng = np.random.default_rng(5)
    q, f = rng.normal(0, 0.1, (1500, 4)), rng.normal(0, 100, (1500, 4))
    a = Plant(default_vehicle(), seed=1)
    a.reserve(10)  # too small on purpose: the record grows twice
    for i in range(1500):
        a.tick(q[i], f[i])
    tr = a.trace()
    kept = {name: np.array(getattr(tr, name)) for name in ("t", "x", "imu", "forces")}
    b = Plant(default_vehicle(), seed=1)
    ref = b.run(q, f)
    np.testing.assert_allclose(tr.x, ref.x, atol=1e-12)
    np.testing.assert_array_equal(tr.forces, f)
    for i in range(20):  # more ticks, then a new sequence written over nothing old
        a.tick(q[i], f[i])
    a.reset()
    a.reserve(1500)
    for i in range(1500):
        a.tick(-q[i], -f[i])
    for name, want in kept.items():
        np.testing.assert_array_equal(getattr(tr, name), want)
    assert a.trace().t.shape == (1500,) and np.array_equal(a.trace().forces, -f)
