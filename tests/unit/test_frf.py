"""FRF estimators against the known discrete full-car model."""

import numpy as np
import pytest

from controller.excitation import multisine_plan, noise_plan
from controller.frf import StreamingFrf, welch_frf
from tests.unit._ident_helpers import REALISTIC_STD, measure, true_model


@pytest.fixture(scope="module")
def setup():
    plan = multisine_plan(period_s=4.096, n_periods=4, lead_in_s=10.0, seed=4)
    return plan, plan.inputs(), true_model()


def _estimate(plan, u, y, chunk=1000):
    s = StreamingFrf(plan)
    for c in range(0, u.shape[0], chunk):
        s.add(u[c:c + chunk], y[c:c + chunk])
    return s


def test_noise_free_estimate_is_exact_with_unit_coherence(setup) -> None:
    plan, u, m = setup
    est = _estimate(plan, u, measure(m, u, np.zeros(3), 0)).estimate()
    ok = np.isfinite(est.H)
    assert ok.sum() == est.freqs_hz.size * 3  # each line: one input, 3 outputs
    H_true = m.frf(est.freqs_hz)
    rel = np.abs(est.H - H_true)[ok] / np.abs(H_true)[ok]
    assert np.max(rel) < 2e-3  # only the decayed transient remains (exp(-10 s / 0.91 s))
    assert np.nanmin(est.coherence) > 0.999


def test_noisy_error_matches_reported_variance_and_coherence_drops(setup) -> None:
    plan, u, m = setup
    est = _estimate(plan, u, measure(m, u, REALISTIC_STD, 1)).estimate()
    ok = np.isfinite(est.H)
    z2 = (np.abs(est.H - m.frf(est.freqs_hz)) ** 2 / est.variance)[ok]
    # With 4 periods the variance has 6 real dof: E[z2] = 6/4 (F distribution); the median ~0.9.
    assert 0.6 < np.median(z2) < 1.3
    assert np.mean(z2 < 16) > 0.97
    loud = _estimate(plan, u, measure(m, u, 30 * REALISTIC_STD, 1)).estimate()
    assert np.nanmedian(loud.coherence) < np.nanmedian(est.coherence) - 0.1


def test_chunking_does_not_change_the_estimate_and_streams(setup) -> None:
    plan, u, m = setup
    y = measure(m, u, REALISTIC_STD, 2)
    a = _estimate(plan, u, y, 997).estimate()
    b = _estimate(plan, u, y, 4096).estimate()
    assert np.allclose(a.H, b.H, equal_nan=True)
    s = StreamingFrf(plan)
    s.add(u[: plan.calibration_samples], y[: plan.calibration_samples])
    cal = s.calibration()
    assert cal is not None and abs(cal.bias[0] - 9.81) < 0.01
    assert s.estimate().n_averages == 0
    s.add(u[plan.calibration_samples:], y[plan.calibration_samples:])
    assert s.periods_done()[0] == plan.n_periods
    assert s.converged(coherence_min=0.5, rel_std_max=0.5, min_fraction=0.5).all()
    assert not s.converged(coherence_min=0.9999, rel_std_max=1e-5).any()


def test_accelerations_option_differentiates_rates(setup) -> None:
    plan, u, m = setup
    y = measure(m, u, np.zeros(3), 0)
    s = StreamingFrf(plan, outputs="accelerations")
    s.add(u, y)
    est = s.estimate()
    m_acc = true_model()
    z = np.exp(2j * np.pi * est.freqs_hz / 500.0)
    Hr = m_acc.frf(est.freqs_hz)
    Hr[:, 1:] *= ((1 - 1 / z) * 500.0)[:, None, None]
    ok = np.isfinite(est.H)
    assert np.max(np.abs(est.H - Hr)[ok] / np.abs(Hr)[ok]) < 2e-3


def test_welch_h1_on_channel_by_channel_noise() -> None:
    m = true_model()
    plan = noise_plan(duration_per_channel_s=40.0, post_vel_std=0.1, force_max=2000.0, seed=5)
    u = plan.inputs()
    y = measure(m, u, REALISTIC_STD, 3)
    est = welch_frf(u, y, 500.0, 1024)
    band = (est.freqs_hz > 0.8) & (est.freqs_hz < 15)
    Ht = m.frf(est.freqs_hz[band])
    z2 = np.abs(est.H[band] - Ht) ** 2 / est.variance[band]
    assert np.median(z2) < 3.0  # errors of the size the variance says (window bias aside)
    assert np.median(est.coherence[band][:, 0, :4]) > 0.8
    with pytest.raises(ValueError, match="nperseg"):
        welch_frf(u[:100], y[:100], 500.0, 1024)


def test_bad_input_raises(setup) -> None:
    plan, u, _ = setup
    with pytest.raises(ValueError, match="outputs"):
        StreamingFrf(plan, outputs="jerk")
    with pytest.raises(ValueError, match="aligned"):
        StreamingFrf(plan).add(u[:10], np.zeros((9, 3)))
    with pytest.raises(ValueError, match="periodic"):
        StreamingFrf(noise_plan(duration_per_channel_s=1.0))
