"""Identification bench: the default 60 s multisine campaign on the true full car, then 24 FRFs,
common-pole fit, balanced truncation, and the NRMSE fit on the paper's bumpy road (fresh data).

``python -m bench_suite.ident_bench`` writes ``bench/results/ident.json``. The plant is the true
linear model (fullcar, ZOH at 500 Hz) with the realistic IMU noise (ASM330 class) added, az biased
by +9.81 m/s^2; the bumpy road is eq. (29) with the right track 0.05 s behind the left (errata).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import scipy.signal

import fullcar
from controller.blackbox import fit_common_poles
from controller.excitation import multisine_plan
from controller.frf import StreamingFrf
from controller.reduction import balanced_truncation, choose_order
from controller.validation import nrmse_fit, simulate

RATE = 500.0
NOISE = {
    "realistic": np.array([0.0093, 1.38e-3, 1.38e-3]),
    "paper": np.array([0.05, 7.1e-5, 7.1e-5]),
}


def bumpy_road_inputs(p: fullcar.FullCarParams, rate_hz: float = RATE, duration_s: float = 6.0,
                      h: float = 0.1, lam: float = 20.0, speed: float = 20.0,
                      lag_lr_s: float = 0.05) -> np.ndarray:
    """Model inputs (N, 8) for the bumpy road: post velocities, zero forces."""
    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    w, dur, tau = 2 * np.pi * speed / lam, 2 * lam / speed, p.wheelbase / speed

    def bump(t0: float) -> np.ndarray:
        tt = t - t0
        return np.where((tt >= 0) & (tt <= dur), h / 2 * (1 - np.cos(w * tt)), 0.0)

    z = np.stack([bump(0.0), bump(lag_lr_s), bump(tau), bump(tau + lag_lr_s)], axis=1)
    return np.hstack([np.diff(z, axis=0) * rate_hz, np.zeros((t.size - 1, 4))])


def _measure(m: fullcar.StateSpace, u: np.ndarray, std: np.ndarray, seed: int) -> np.ndarray:
    _, y, _ = scipy.signal.dlsim((m.A, m.B, m.C, m.D, m.dt), u)
    y = np.asarray(y)
    return y + np.random.default_rng(seed).standard_normal(y.shape) * std + [9.81, 0.0, 0.0]


def run(noise: str = "realistic", seed: int = 0) -> dict:
    """Run the campaign and the identification; return the measured numbers."""
    p = fullcar.FullCarParams()
    truth = fullcar.linear_imu_model(p, 1.0 / RATE)
    plan = multisine_plan(RATE, seed=seed)
    u = plan.inputs()
    y = _measure(truth, u, NOISE[noise], seed + 1)
    t0 = time.perf_counter()
    frf = StreamingFrf(plan)
    for c in range(0, u.shape[0], plan.period_samples):  # as the bench would, period by period
        frf.add(u[c:c + plan.period_samples], y[c:c + plan.period_samples])
    est = frf.estimate()
    cal = frf.calibration()
    t1 = time.perf_counter()
    model, rep = fit_common_poles(est)
    t2 = time.perf_counter()
    assert cal is not None
    u_rms = np.sqrt(np.mean(u[plan.calibration_samples:] ** 2, axis=0))
    red, hsv = balanced_truncation(model, 14, input_scale=u_rms, output_scale=cal.std)
    t3 = time.perf_counter()
    ub = bumpy_road_inputs(p)
    y_true = simulate(truth, ub)
    y_fresh = _measure(truth, ub, NOISE[noise], seed + 2) - cal.bias
    y_hat = simulate(red, ub)
    s = np.log(np.linalg.eigvals(red.A).astype(complex)) * RATE
    modes = sorted((round(float(abs(x)) / (2 * np.pi), 4), round(float(-x.real / abs(x)), 4))
                   for x in s if x.imag > 0)
    return {
        "noise_profile": noise,
        "campaign_s": plan.duration_s,
        "calibration_s": plan.calibration_samples / RATE,
        "period_s": plan.period_samples / RATE,
        "n_periods": plan.n_periods,
        "lead_in_s": plan.lead_in_samples / RATE,
        "post_disp_peak_m": float(np.max(np.abs(plan.post_displacement()))),
        "post_vel_rms_mps": [round(float(x), 3) for x in u_rms[:4]],
        "force_rms_n": [round(float(x), 1) for x in u_rms[4:]],
        "force_peak_n": float(np.max(np.abs(u[:, 4:]))),
        "fit_percent_vs_fresh_measured": [round(float(x), 2) for x in nrmse_fit(y_fresh, y_hat)],
        "fit_percent_vs_noise_free": [round(float(x), 2) for x in nrmse_fit(y_true, y_hat)],
        "fit_percent_full_model_vs_noise_free": [
            round(float(x), 2) for x in nrmse_fit(y_true, simulate(model, ub))],
        "noise_ceiling_percent": [round(float(x), 2) for x in
                                  100 * (1 - NOISE[noise] / np.std(y_true, axis=0))],
        "fit_order_poles": rep.order,
        "fit_states": model.n_states,
        "fit_chi2_per_dof": round(rep.chi2_per_dof, 3),
        "fit_order_scan_aic": {str(k): round(v, 1) for k, v in rep.order_scan.items()},
        "reduced_order": red.n_states,
        "order_by_criterion_tol_1e-2": choose_order(hsv, 1e-2 * hsv[0]),
        "hankel_singular_values": [round(float(x), 4) for x in hsv[:30]],
        "reduced_modes_hz_damping": modes,
        "wall_s": {"frf": round(t1 - t0, 4), "fit": round(t2 - t1, 4),
                   "reduction": round(t3 - t2, 4), "identification_total": round(t3 - t0, 4)},
    }


def main() -> None:
    out = {"realistic": run("realistic"), "paper": run("paper")}
    path = Path("bench/results/ident.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
