"""Common-pole rational fit: a small known MIMO system, then the full car from a noisy campaign."""

import numpy as np
import pytest

from controller.blackbox import fit_common_poles
from controller.excitation import multisine_plan
from controller.frf import FrfEstimate, StreamingFrf
from fullcar import StateSpace
from tests.unit._ident_helpers import REALISTIC_STD, measure, true_model

DT = 1.0 / 500.0


def _known_system() -> StateSpace:
    rng = np.random.default_rng(11)
    s = np.array([-3 + 2j * np.pi * 2.0, -8 + 2j * np.pi * 7.5, -20 + 2j * np.pi * 15.0])
    z = np.exp(s * DT)
    blocks = [np.array([[p.real, -p.imag], [p.imag, p.real]]) for p in z]
    A = np.zeros((6, 6))
    for i, b in enumerate(blocks):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = b
    return StateSpace(A, rng.standard_normal((6, 8)), rng.standard_normal((3, 6)),
                      rng.standard_normal((3, 8)) * 0.1, DT), z


def _interleaved_frf(model: StateSpace, rel_noise: float, seed: int) -> FrfEstimate:
    f = np.arange(1, 321) * 0.125  # 0.125 .. 40 Hz, input j on every 8th line
    H = model.frf(f)
    mask = (np.arange(f.size)[:, None] % 8) == np.arange(8)[None, :]
    rng = np.random.default_rng(seed)
    var = (rel_noise * np.abs(H)) ** 2 + 1e-30
    H = H + np.sqrt(var / 2) * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
    H = np.where(mask[:, None, :], H, np.nan)
    var = np.where(mask[:, None, :], var, np.nan)
    return FrfEstimate(f, H, np.where(mask[:, None, :], 1.0, np.nan), var, 6, "rates", 500.0)


def test_recovers_poles_of_a_small_known_mimo_system() -> None:
    model, z_true = _known_system()
    est = _interleaved_frf(model, 0.0, 0)
    fitted, rep = fit_common_poles(est, order=6)
    upper = np.sort_complex(rep.poles_z[rep.poles_z.imag > 0])
    assert np.allclose(upper, np.sort_complex(z_true), atol=1e-8)
    f = np.linspace(0.1, 40.0, 97)
    assert np.allclose(fitted.frf(f), model.frf(f), rtol=1e-6, atol=1e-8)
    assert fitted.n_states == 18  # 3 outputs x 6 poles, before reduction


def test_order_search_picks_the_true_order_with_noise() -> None:
    model, z_true = _known_system()
    est = _interleaved_frf(model, 0.01, 1)
    _, rep = fit_common_poles(est, orders=(4, 6, 8, 10))
    assert rep.order == 6
    assert 0.7 < rep.chi2_per_dof < 1.3
    upper = np.sort_complex(rep.poles_z[rep.poles_z.imag > 0])
    assert np.allclose(upper, np.sort_complex(z_true), atol=2e-3)


def test_full_car_modes_from_a_noisy_60_s_campaign() -> None:
    m = true_model()
    plan = multisine_plan(seed=0)
    u = plan.inputs()
    s = StreamingFrf(plan)
    s.add(u, measure(m, u, REALISTIC_STD, 9))
    model, rep = fit_common_poles(s.estimate())
    ev = np.linalg.eigvals(true_model().A)
    ev = ev[np.abs(ev.imag) > 1e-9]
    sc = np.log(ev) / DT
    f_true = np.abs(sc[sc.imag > 0]) / (2 * np.pi)
    z_true = -sc[sc.imag > 0].real / np.abs(sc[sc.imag > 0])
    assert f_true.size == 7
    for f, zeta in zip(f_true, z_true, strict=True):
        # Every true mode pair has a fitted one within 1% in frequency and 0.02 in damping.
        # (The 9.40/9.42 Hz doublet is 0.2% apart: at this noise one pole pair serves both.)
        k = np.argmin(np.abs(rep.freqs_hz - f) / f + np.abs(rep.damping - zeta))
        assert abs(rep.freqs_hz[k] - f) / f < 0.01
        assert abs(rep.damping[k] - zeta) < 0.02
    assert np.all(np.abs(rep.poles_z) < 1.0)
    assert model.dt == pytest.approx(DT)


def test_bad_frf_raises() -> None:
    model, _ = _known_system()
    est = _interleaved_frf(model, 0.0, 0)
    est.H = est.H[:, :2]
    with pytest.raises(ValueError, match=r"frf\.H"):
        fit_common_poles(est)
