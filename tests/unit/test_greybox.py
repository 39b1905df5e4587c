"""Grey-box fit: recovers the physical parameters from noisy FRFs of the true model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray

from controller.greybox import FIT_NAMES, LINEAR_NAMES, fit_greybox, model_frf
from fullcar import FullCarParams, linear_imu_model

RATE = 500.0


@dataclass
class Frf:
    freqs_hz: NDArray[np.float64]
    H: NDArray[np.complex128]
    variance: NDArray[np.float64]
    outputs: str = "rates"


def noisy_frf(p: FullCarParams, rel: float, seed: int, inputs: range = range(8)) -> Frf:
    """Interleaved-grid FRFs (input j on every 8th line) with complex Gaussian noise."""
    f = np.arange(1, 328) / 8.192
    H = model_frf(p, f, 1.0 / RATE)
    var = (rel * np.abs(H) + 1e-5) ** 2
    rng = np.random.default_rng(seed)
    noise = np.sqrt(var / 2) * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
    out = np.full(H.shape, np.nan + 0j)
    for j in inputs:
        out[j::8, :, j] = (H + noise)[j::8, :, j]
    return Frf(f, out, var)


def start_off(p: FullCarParams, frac: float) -> FullCarParams:
    """Every positive parameter 30% off (alternating sign), the lever arms zero."""
    changes = {n: getattr(p, n) * (1 + frac * (-1) ** i)
               for i, n in enumerate(FIT_NAMES) if n not in LINEAR_NAMES}
    return p.replace(**changes, ex=0.0, ey=0.0, cg_y=0.0)


def test_model_frf_matches_the_15_state_model() -> None:
    p = FullCarParams(ex=0.2, ey=-0.1, cg_y=0.05)
    f = np.linspace(0.1, 60.0, 50)
    H = model_frf(p, f, 1.0 / RATE)
    ref = linear_imu_model(p, 1.0 / RATE).frf(f)
    assert np.max(np.abs(H - ref)) < 1e-9 * np.max(np.abs(ref))


@pytest.mark.parametrize("truth", [
    FullCarParams(ex=0.1, ey=-0.05),
    FullCarParams(a=1.219, b=1.461, cg_y=0.0725, ex=-0.305, ey=-0.0725),  # CG shifted 20%
])
def test_recovers_parameters_from_30_percent_off(truth: FullCarParams) -> None:
    frf = noisy_frf(truth, rel=0.002, seed=1)
    res = fit_greybox(frf, start_off(truth, 0.3), RATE)
    for name in FIT_NAMES:
        est, true = getattr(res.params, name), getattr(truth, name)
        if name in LINEAR_NAMES:
            assert abs(est - true) < 3e-3, name
        else:
            assert abs(est / true - 1) < 0.01, name
        assert res.stderr[name] > 0
        # the reported standard error is of the right size (within 6 sigma)
        assert abs(est - true) < 6 * res.stderr[name] + 1e-4, name
    assert res.jacobian_condition < 1e4
    assert res.params.zmax == truth.zmax


def test_road_inputs_alone_leave_the_scale_direction_unidentified() -> None:
    truth = FullCarParams()
    road_only = fit_greybox(noisy_frf(truth, 0.002, 2, range(4)), truth, RATE, max_nfev=5)
    full = fit_greybox(noisy_frf(truth, 0.002, 2), truth, RATE, max_nfev=5)
    assert road_only.jacobian_condition > 100 * full.jacobian_condition


def test_bad_frf_shape_is_a_clear_error() -> None:
    frf = Frf(np.ones(3), np.ones((3, 3, 4), complex), np.ones((3, 3, 4)))
    with pytest.raises(ValueError, match="expected"):
        fit_greybox(frf, FullCarParams(), RATE)
