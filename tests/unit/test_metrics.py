"""Metrics: definitions, the ISO 2631-1 Wk weighting, and the paper's passive Table 2 column."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from fullcar import FullCarParams
from fullcar.paper import PAPER_PASSIVE
from sim.metrics import (
    METRIC_NAMES,
    compute_metrics,
    trace_metrics,
    wk_analog,
    wk_sos,
    wk_weighted,
)
from sim.plant import Plant
from sim.roads import make_road
from sim.vehicle import default_vehicle

# ISO 2631-1:1997 Table 3, Wk weighting factors (x1000) at third-octave nominal frequencies.
WK_TABLE = {0.5: 418, 1.0: 482, 2.0: 531, 4.0: 967, 6.3: 1054, 8.0: 1036, 12.5: 902,
            16.0: 768, 31.5: 405}


@pytest.mark.parametrize(("f", "w"), WK_TABLE.items())
def test_wk_analog_matches_standard_table(f: float, w: int) -> None:
    num, den = wk_analog()
    _, h = scipy.signal.freqs(num, den, worN=[2 * np.pi * f])
    assert abs(h[0]) == pytest.approx(w / 1000, rel=0.03)


def test_wk_discrete_matches_analog_below_40hz() -> None:
    num, den = wk_analog()
    f = np.array([0.5, 1.0, 4.0, 6.0, 10.0, 20.0, 31.5])
    _, ha = scipy.signal.freqs(num, den, worN=2 * np.pi * f)
    _, hd = scipy.signal.sosfreqz(wk_sos(500.0), worN=f, fs=500.0)
    np.testing.assert_allclose(np.abs(hd), np.abs(ha), rtol=0.03)
    # A 6 Hz sine of 1 m/s^2 RMS is weighted by ~1.05; a 0.2 Hz one almost removed.
    t = np.arange(0, 20, 1 / 500)
    y = wk_weighted(np.sqrt(2) * np.sin(2 * np.pi * 6 * t), 500.0)
    assert np.sqrt(np.mean(y[5000:] ** 2)) == pytest.approx(1.05, rel=0.02)
    y = wk_weighted(np.sqrt(2) * np.sin(2 * np.pi * 0.2 * t), 500.0)
    assert np.sqrt(np.mean(y[5000:] ** 2)) < 0.15


def test_metric_definitions_on_synthetic_motion() -> None:
    p = FullCarParams()
    n = 1000
    t = np.arange(n) / 500.0
    az = 2.0 * np.sin(2 * np.pi * 5 * t)
    acc = np.stack([az, 0.5 * np.cos(2 * np.pi * 5 * t), -0.25 * np.ones(n)], axis=1)
    static = np.array(p.static_wheel_loads())
    tyre = np.tile(0.1 * static / p.kt, (n, 1))  # eta = 0.1 everywhere
    susp = np.zeros((n, 4))
    susp[10] = [0.02, -0.04, 0.0, 0.08]
    forces = np.zeros((n, 4))
    forces[3, 2] = -700.0
    m = compute_metrics(p, az, acc, tyre, susp, 500.0, forces)
    assert set(m) == set(METRIC_NAMES)
    assert m["peak_zddot_m"] == pytest.approx(2.0, rel=1e-3)
    assert m["rms_zddot_m"] == pytest.approx(np.sqrt(2), rel=1e-3)
    assert m["rms_thetaddot"] == pytest.approx(0.5 / np.sqrt(2), rel=1e-3)
    assert m["peak_phiddot"] == pytest.approx(0.25)
    np.testing.assert_allclose(m["rms_eta"], 0.1)
    np.testing.assert_allclose(m["peak_mu"], [0.25, 0.5, 0.0, 1.0])
    np.testing.assert_allclose(m["peak_force_n"], [0, 0, 700, 0])
    wk, rms = np.mean(m["iso2631_wk_rms"]), np.mean(m["rms_zddot_m"])
    assert 0.0 < wk < rms * 1.1


@pytest.fixture(scope="module")
def bumpy() -> dict[str, float | list[float]]:
    v = default_vehicle()
    road = make_road("bumpy", wheelbase=v.params.wheelbase)
    plant = Plant(v)
    return trace_metrics(plant.run(road.v), plant.params, plant.rate_hz)


# Errata: tyre loads and deflections within 4-5%, roll within 6%, pitch 7-10% high, bounce 4-9%
# low. Measured (500 Hz): eta 0.201 0.140 0.216 0.247; mu 0.327 0.225 0.690 0.782; heave peak
# 3.715 rms 1.489; pitch 2.304 / 1.066; roll 0.922 / 0.396.
TOL = {"rms_eta": (-0.05, 0.05), "peak_mu": (-0.05, 0.05), "peak_phiddot": (-0.07, 0.07),
       "rms_phiddot": (-0.07, 0.07), "peak_thetaddot": (0.0, 0.12), "rms_thetaddot": (0.0, 0.12),
       "peak_zddot_m": (-0.10, 0.0), "rms_zddot_m": (-0.10, 0.0)}


@pytest.mark.parametrize("name", TOL)
def test_passive_bumpy_reproduces_table2(bumpy: dict, name: str) -> None:
    lo, hi = TOL[name]
    ours = np.atleast_1d(bumpy[name])
    paper = np.atleast_1d(PAPER_PASSIVE["bumpy"][name])
    rel = ours / paper - 1.0
    assert np.all((rel >= lo) & (rel <= hi)), (name, ours, paper, rel)
    assert np.all(np.array(bumpy["peak_force_n"]) == 0.0)


def test_passive_iso_c_is_about_a_quarter_above_the_paper() -> None:
    """Gd(n0) = 256e-6 against the paper's ~160e-6: amplitudes sqrt(256/160) = 1.26 higher."""
    v = default_vehicle()
    road = make_road("iso-C", wheelbase=v.params.wheelbase)
    plant = Plant(v)
    m = trace_metrics(plant.run(road.v), plant.params, plant.rate_hz)
    paper = PAPER_PASSIVE["iso-C"]
    keys = ("rms_zddot_m", "rms_thetaddot", "rms_phiddot", "rms_eta")
    ratios = np.concatenate([np.atleast_1d(m[k]) / np.atleast_1d(paper[k]) for k in keys])
    assert 1.0 < float(np.exp(np.mean(np.log(ratios)))) < 1.6, ratios
