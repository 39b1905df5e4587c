"""Excitation plans: orthogonal interleaved multisines, crest factor, limits, timeline."""

import numpy as np
import pytest

from controller.excitation import crest_factor, multisine_plan, noise_plan


@pytest.fixture(scope="module")
def plan():
    return multisine_plan(seed=1)


def test_default_campaign_fits_in_60_s(plan) -> None:
    assert plan.duration_s <= 60.0
    assert plan.n_samples == plan.inputs().shape[0]


def test_each_line_excites_exactly_one_input(plan) -> None:
    exc = plan.excited[0]
    f = plan.freqs_hz()
    in_band = (f >= 0.1) & (f <= 40.0)
    assert np.all(exc.sum(axis=1)[in_band] == 1)
    assert not exc[~in_band].any()
    # Orthogonality in the signal: one steady-state period's DFT is nonzero only on own lines.
    u = plan.inputs()
    start = plan.calibration_samples + plan.lead_in_samples
    U = np.fft.rfft(u[start:start + plan.period_samples], axis=0)
    for j in range(8):
        own = np.abs(U[exc[:, j], j])
        other = np.abs(U[~exc[:, j] & (np.arange(f.size) > 0), j])
        assert other.max() < 1e-9 * own.min()


def test_crest_factor_and_limits(plan) -> None:
    u = plan.inputs()[plan.calibration_samples:]
    cf = crest_factor(u[:, 4:])
    assert np.all(cf < 2.6)  # random phases alone give ~3-4
    z = plan.post_displacement()
    assert np.max(np.abs(z)) <= 0.09 + 1e-12
    assert np.allclose(np.sqrt(np.mean(u[:, 4:] ** 2, axis=0)), 500.0, rtol=0.02)
    assert np.max(np.abs(u[:, 4:])) < 5000.0


def test_velocity_integrates_to_displacement_and_command_matches(plan) -> None:
    u = plan.inputs()
    z = plan.post_displacement()
    assert np.allclose(np.cumsum(u[:, :4], axis=0) * plan.dt, z[1:], atol=1e-9)
    for k in (0, plan.calibration_samples - 1, plan.calibration_samples, 7777, plan.n_samples - 1):
        disp, vel, force = plan.command(k)
        assert np.allclose(disp, z[k]) and np.allclose(vel, u[k, :4])
        assert np.allclose(force, u[k, 4:])
    assert np.all(u[: plan.calibration_samples] == 0.0)
    with pytest.raises(ValueError, match="tick"):
        plan.command(-1)


def test_sequential_plan_has_one_input_per_block() -> None:
    p = multisine_plan(period_s=1.024, n_periods=2, lead_in_s=0.5, simultaneous=False)
    assert p.n_blocks == 8
    assert np.all(p.excited.any(axis=1) == np.eye(8, dtype=bool))


def test_noise_plan_limits_and_channel_by_channel() -> None:
    p = noise_plan(duration_per_channel_s=20.0, seed=2)
    u = p.inputs()
    assert np.max(np.abs(p.post_displacement())) <= 0.1 + 1e-12
    assert np.max(np.abs(u[:, 4:])) <= 100.0 + 1e-9
    blocks = u[p.calibration_samples:].reshape(8, -1, 8)
    for b in range(8):
        active = np.flatnonzero(np.any(blocks[b] != 0.0, axis=0))
        assert list(active) == [b]


def test_bad_arguments_raise() -> None:
    with pytest.raises(ValueError, match="band_hz"):
        multisine_plan(band_hz=(10.0, 5.0))
    with pytest.raises(ValueError, match="n_periods"):
        multisine_plan(n_periods=1)
