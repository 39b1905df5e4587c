"""NRMSE fit (MATLAB compare) and the model simulation on the aligned timeline."""

import numpy as np
import pytest

from controller.validation import nrmse_fit, simulate, validate
from tests.unit._ident_helpers import measure, true_model


def test_nrmse_values() -> None:
    rng = np.random.default_rng(0)
    y = rng.standard_normal((500, 3))
    assert np.allclose(nrmse_fit(y, y), 100.0)
    assert np.allclose(nrmse_fit(y, np.broadcast_to(y.mean(axis=0), y.shape)), 0.0)
    assert np.allclose(nrmse_fit(y, 0.9 * y + 0.1 * y.mean(axis=0)), 90.0)
    with pytest.raises(ValueError, match="shapes"):
        nrmse_fit(y, y[:, :2])


def test_simulate_matches_truth_and_feedthrough() -> None:
    m = true_model()
    u = np.zeros((50, 8))
    u[0, 4] = 100.0  # a force impulse is felt by az at the same tick (D)
    y = simulate(m, u)
    assert y[0, 0] == pytest.approx(m.D[0, 4] * 100.0)
    assert np.allclose(validate(m, u, measure(m, u, np.zeros(3), 0) - [9.81, 0, 0]), 100.0)
