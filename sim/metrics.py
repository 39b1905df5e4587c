"""The paper's Table 2 measures and the ISO 2631-1 Wk-weighted RMS, from the true motion.

All computed over the whole run from the plant's noise-free trace (:class:`sim.plant.PlantTrace`):

- ``peak_zddot_m``, ``rms_zddot_m``: vertical acceleration at the IMU, gravity removed,
  ``zs'' - ex theta'' + ey phi''`` (m/s^2);
- ``peak_thetaddot``, ``rms_thetaddot``, ``peak_phiddot``, ``rms_phiddot``: pitch and roll
  accelerations of the body (rad/s^2);
- ``rms_eta`` (4): relative tyre load ``kt * tyre deflection / static wheel load``, the static
  loads ``g (b ms / (2(a+b)) + mf)`` front and ``g (a ms / (2(a+b)) + mr)`` rear;
- ``peak_mu`` (4): ``|suspension deflection| / zmax``;
- ``iso2631_wk_rms``: RMS of the vertical acceleration at the IMU weighted by ISO 2631-1:1997
  ``Wk`` (m/s^2);
- ``peak_force_n`` (4): largest actuator force magnitude per corner (N; zeros when passive).

The Wk filter (ISO 2631-1 Annex A) is the product of band limiting (2nd-order Butterworth
high-pass at f1 = 0.4 Hz and low-pass at f2 = 100 Hz), the acceleration-velocity transition
``(1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)`` (f3 = f4 = 12.5 Hz, Q4 = 0.63) and the upward step
``(1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2) * (w5/w6)^2`` (f5 = 2.37 Hz,
Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91). scipy has no ISO 2631 weighting, so the analogue filter is
written here from the standard's constants and discretised by scipy's bilinear transform
(prewarped at 6 Hz, the weighting's peak).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.signal
from numpy.typing import NDArray

from fullcar import FullCarParams

FloatArray = NDArray[np.float64]
G = 9.81
METRIC_NAMES = (
    "peak_zddot_m", "rms_zddot_m", "peak_thetaddot", "rms_thetaddot", "peak_phiddot",
    "rms_phiddot", "rms_eta", "peak_mu", "iso2631_wk_rms", "peak_force_n",
)  # fmt: skip

# ISO 2631-1:1997 Table A.1, weighting Wk.
WK = {"f1": 0.4, "f2": 100.0, "q1": 1.0 / math.sqrt(2.0), "f3": 12.5, "f4": 12.5, "q4": 0.63,
      "f5": 2.37, "q5": 0.91, "f6": 3.35, "q6": 0.91}


def _poly_mul(*ps: list[float]) -> FloatArray:
    out = np.array([1.0])
    for p in ps:
        out = np.polymul(out, np.asarray(p, dtype=float))
    return out


def wk_analog() -> tuple[FloatArray, FloatArray]:
    """Numerator and denominator (descending powers of s) of the analogue Wk weighting."""
    c = WK
    w1, w2, w3, w4, w5, w6 = (2 * math.pi * c[k] for k in ("f1", "f2", "f3", "f4", "f5", "f6"))
    q1 = c["q1"]
    hp = ([1.0, 0.0, 0.0], [1.0, w1 / q1, w1**2])
    lp = ([w2**2], [1.0, w2 / q1, w2**2])
    tr = ([1.0 / w3, 1.0], [1.0 / w4**2, 1.0 / (c["q4"] * w4), 1.0])
    k = (w5 / w6) ** 2
    st = ([k / w5**2, k / (c["q5"] * w5), k], [1.0 / w6**2, 1.0 / (c["q6"] * w6), 1.0])
    num = _poly_mul(hp[0], lp[0], tr[0], st[0])
    den = _poly_mul(hp[1], lp[1], tr[1], st[1])
    return num, den


def wk_sos(rate_hz: float) -> FloatArray:
    """Second-order sections of the discretised Wk filter at ``rate_hz``."""
    num, den = wk_analog()
    z, p, k = scipy.signal.tf2zpk(num, den)
    zd, pd, kd = scipy.signal.bilinear_zpk(z, p, k, fs=_prewarp_fs(rate_hz))
    return np.asarray(scipy.signal.zpk2sos(zd, pd, kd), dtype=float)


def _prewarp_fs(rate_hz: float, f_match: float = 6.0) -> float:
    # bilinear_zpk maps s = 2 fs (z-1)/(z+1); choosing this fs makes f_match exact.
    wd = 2 * math.pi * f_match / rate_hz
    return math.pi * f_match / math.tan(wd / 2)


def wk_weighted(acc: FloatArray, rate_hz: float) -> FloatArray:
    """Vertical acceleration filtered by Wk (from rest), same shape, m/s^2."""
    return np.asarray(scipy.signal.sosfilt(wk_sos(rate_hz), np.asarray(acc, dtype=float)))


def _rms(x: FloatArray, axis: int = 0) -> FloatArray:
    return np.sqrt(np.mean(np.square(x), axis=axis))


def _peak(x: FloatArray, axis: int = 0) -> FloatArray:
    return np.max(np.abs(x), axis=axis)


def compute_metrics(
    params: FullCarParams,
    az_imu: FloatArray,
    acc_cg: FloatArray,
    tyre_defl: FloatArray,
    susp_defl: FloatArray,
    rate_hz: float,
    forces: FloatArray | None = None,
) -> dict[str, float | list[float]]:
    """All metrics over the given samples.

    Parameters
    ----------
    params : FullCarParams
        The true vehicle (kt, zmax, static loads).
    az_imu : (N,) vertical acceleration at the IMU, gravity removed, m/s^2
    acc_cg : (N, 3) ``[zs'', theta'', phi'']``
    tyre_defl, susp_defl : (N, 4) m, FL FR RL RR
    rate_hz : float
    forces : (N, 4) N or None

    Returns
    -------
    dict
        Names as in :data:`METRIC_NAMES`; lists for the per-corner ones.
    """
    az = np.asarray(az_imu, dtype=float)
    acc = np.asarray(acc_cg, dtype=float)
    if az.size == 0:
        raise ValueError("metrics: empty run: expected at least one sample")
    static = np.asarray(params.static_wheel_loads(G))
    eta = params.kt * np.asarray(tyre_defl, dtype=float) / static
    mu = np.asarray(susp_defl, dtype=float) / params.zmax
    f = np.zeros((az.size, 4)) if forces is None else np.asarray(forces, dtype=float)
    return {
        "peak_zddot_m": float(_peak(az)),
        "rms_zddot_m": float(_rms(az)),
        "peak_thetaddot": float(_peak(acc[:, 1])),
        "rms_thetaddot": float(_rms(acc[:, 1])),
        "peak_phiddot": float(_peak(acc[:, 2])),
        "rms_phiddot": float(_rms(acc[:, 2])),
        "rms_eta": [float(v) for v in _rms(eta)],
        "peak_mu": [float(v) for v in _peak(mu)],
        "iso2631_wk_rms": float(_rms(wk_weighted(az, rate_hz))),
        "peak_force_n": [float(v) for v in _peak(f)],
    }


def trace_metrics(trace: object, params: FullCarParams, rate_hz: float) -> dict[str, float |
                                                                                  list[float]]:
    """:func:`compute_metrics` from a :class:`sim.plant.PlantTrace`."""
    from sim.plant import PlantTrace

    if not isinstance(trace, PlantTrace):
        raise TypeError(f"trace {type(trace).__name__}: expected a PlantTrace")
    return compute_metrics(params, trace.az_imu, trace.acc_cg, trace.tyre_defl,
                           trace.susp_defl, rate_hz, trace.forces)


