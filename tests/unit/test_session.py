"""The controller session: phases in order, one-sample timeline, missing samples, save/load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig
from sim.plant import Plant
from sim.vehicle import default_vehicle

RATE = 500.0


def short_plan():
    return multisine_plan(RATE, period_s=2.048, n_periods=3, lead_in_s=2.0, calibration_s=0.5,
                          seed=4)


@pytest.fixture(scope="module")
def run() -> dict:
    """Drive a session through a short campaign on the plant, tick by tick."""
    plant = Plant(default_vehicle(), rate_hz=RATE, seed=2)
    plan = short_plan()
    session = ControllerSession(SessionConfig(rate_hz=RATE, nominal=plant.params.replace(
        ms=2000.0, kf=90000.0, Iy=4400.0)), plan)
    phases, cmds = [session.phase], []
    cmd_forces, cmd_vel = np.zeros(4), np.zeros(4)
    applied = []
    for k in range(plan.n_samples + 3):
        applied.append(np.r_[cmd_vel, cmd_forces])
        y = plant.tick(cmd_vel, cmd_forces)
        cmd = session.on_sample(k, y)
        cmds.append(cmd)
        cmd_forces, cmd_vel = cmd.forces, cmd.post_vel
        if session.phase != phases[-1]:
            phases.append(session.phase)
    return {"session": session, "phases": phases, "applied": np.array(applied), "plan": plan,
            "plant": plant}


def test_phases_in_order(run: dict) -> None:
    assert run["phases"] == ["waiting", "calibrating", "exciting", "identifying", "closed_loop"]
    s = run["session"]
    assert s.campaign_ticks == run["plan"].n_samples
    assert s.calibration is not None and abs(s.calibration.bias[0] - 9.81) < 0.1
    assert s.identified is not None and s.identified.greybox is not None
    assert abs(s.identified.greybox.params.ms / 2160.0 - 1) < 0.03


def test_commands_follow_the_plan_one_tick_later(run: dict) -> None:
    plan_u = run["plan"].inputs()
    applied = run["applied"]
    # tick 0 has the initial zero command; tick k+1 gets plan index k
    assert np.allclose(applied[0], 0)
    assert np.allclose(applied[1:plan_u.shape[0] + 1], plan_u)


def closed_loop_session() -> ControllerSession:
    s = ControllerSession(SessionConfig(rate_hz=RATE, hold_ticks=2, resync_ticks=5),
                          short_plan())
    from controller.calibration import NoiseCalibration
    from controller.design import design_lqg, physical_design_model

    s.calibration = NoiseCalibration(np.array([9.81, 0, 0]), np.array([1e-4, 2e-6, 2e-6]), 100)
    lqg, _ = design_lqg(physical_design_model(default_vehicle().params, 1 / RATE),
                        s.calibration.variance)
    s.engage(lqg)
    return s


def test_missing_samples_hold_then_zero_then_resync() -> None:
    s = closed_loop_session()
    rng = np.random.default_rng(0)
    imu = lambda: np.r_[0, 0, 9.81 + rng.normal(0, 0.5), rng.normal(0, 0.05, 3)]  # noqa: E731
    for k in range(20):
        last = s.on_sample(k, imu())
    assert last.mode == "active" and np.any(last.forces != 0)
    held = s.on_missing(20)
    assert held.mode == "hold" and np.array_equal(held.forces, last.forces)
    assert s.on_sample(21, np.full(6, np.nan)).mode == "hold"
    zero = s.on_missing(22)
    assert zero.mode == "zero" and not np.any(zero.forces)
    modes = [s.on_sample(k, imu()).mode for k in range(23, 31)]
    assert modes[:5] == ["resync"] * 5 and modes[5:] == ["active"] * 3
    # a jump in k (samples never reported) counts as missing too
    assert s.on_sample(40, imu()).mode == "resync"


def test_a_long_silence_restarts_the_estimator_from_rest() -> None:
    """Longer than the resync: the estimator starts from rest at zero force (the plant's
    timeout zeroed it) instead of predicting through every silent tick in one tick."""
    s, fresh = closed_loop_session(), closed_loop_session()
    rng = np.random.default_rng(1)
    imu = lambda: np.r_[0, 0, 9.81 + rng.normal(0, 0.5), rng.normal(0, 0.05, 3)]  # noqa: E731
    for k in range(20):
        last = s.on_sample(k, imu())
    assert np.any(last.forces != 0)
    y = imu()
    after = s.on_sample(20 + 10_000, y)
    first = fresh.on_sample(0, y)
    assert after.mode == "resync" and not np.any(after.forces)
    assert s.lqg is not None and fresh.lqg is not None
    np.testing.assert_array_equal(s.lqg.x_prior, fresh.lqg.x_prior)
    assert first.mode == "active"
    modes = [s.on_sample(20 + 10_001 + j, imu()).mode for j in range(5)]
    assert modes == ["resync"] * 4 + ["active"]


def test_save_and_restart_from_model(run: dict, tmp_path: Path) -> None:
    s = run["session"]
    path = s.save_model(tmp_path / "model.npz")
    with np.load(path) as z:
        for key in ("kf_A", "K", "frf_H", "frf_coherence", "hsv", "param_values", "model_Cz"):
            assert key in z
    loaded = ControllerSession.from_model(path)
    assert loaded.phase == "closed_loop"
    s.restart_closed_loop()
    rng = np.random.default_rng(5)
    for k in range(50):
        y = np.r_[0, 0, 9.81, 0, 0, 0] + rng.normal(0, 0.01, 6)
        a, b = s.on_sample(k, y), loaded.on_sample(k, y)
        assert np.allclose(a.forces, b.forces)
    # the saturation metric survives the file: saturated commands agree too
    assert s.lqg is not None and loaded.lqg is not None
    assert s.lqg.H is not None and np.allclose(s.lqg.H, loaded.lqg.H)
    # so does the road-adaptive gain: the rough inputs below blend it in on both
    assert s.lqg.rough is not None and loaded.lqg.rough is not None
    assert np.array_equal(s.lqg.rough.K, loaded.lqg.rough.K)
    assert s.lqg.rough.levels == loaded.lqg.rough.levels
    saturated = rate_limited = 0
    step = s.config.force_rate_limit / s.config.rate_hz
    assert loaded.lqg.rate_step == pytest.approx(step)  # the actuators' rate limit, per tick
    last = s._sent.copy()
    for k in range(50, 150):
        y = np.r_[0, 0, 9.81 + 30.0 * np.sign(np.sin(0.1 * k)), 0, 0.5 * np.cos(k),
                  0.5 * np.sin(k)]
        a, b = s.on_sample(k, y), loaded.on_sample(k, y)
        assert np.allclose(a.forces, b.forces)
        saturated += int(np.max(np.abs(a.forces)) >= s.lqg.force_limit - 1e-6)
        change = np.max(np.abs(a.forces - last))
        assert change <= step + 1e-6
        rate_limited += int(change >= step - 1e-6)
        last = a.forces
    assert saturated > 0 and rate_limited > 0
    assert s.lqg.rough.alpha > 0 and loaded.lqg.rough.alpha == s.lqg.rough.alpha
    with pytest.raises(FileNotFoundError):
        ControllerSession.from_model(tmp_path / "nope.npz")


def test_bad_sample_shape_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="expected"):
        ControllerSession(SessionConfig(), short_plan()).on_sample(0, np.zeros(5))
