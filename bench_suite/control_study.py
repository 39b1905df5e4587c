"""Offline design study (not a test): LQG / preview-LQG weights on the true linear model.

``python -m bench_suite.control_study [--noise paper|realistic] [--preview] [--search N]``

Fast stand-in for the full pipeline: the 14-state true model of the sedan, the sim's bumpy
road, white IMU noise of the profile's per-sample std, the LQG designed by
:func:`controller.design.design_lqg` (with its peak_mu <= 0.9 check) on the true model (the
oracle's route), clipped forces, one-sample delay. Reports the 7 Table 2 RMS rows as ratios to
passive. ``--search N``: N random candidates around the defaults (per-output acceleration,
tyre-load front/rear, deflection rear ratio, force weight, observer road std front/rear); the
best by ``max(heave / 0.22, pitch / 0.110)`` then by the worst row against the paper.
The final numbers are always re-measured with ``bench_suite.control_bench`` (the real plant).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

from bench_suite.control_bench import PAPER_RATIOS
from controller.design import default_weights, design_lqg, physical_design_model
from sim.roads import bumpy_road, iso_road

NOISE_STD = {"realistic": np.array([0.0093, 1.38e-3, 1.38e-3]),
             "paper": np.array([0.05, 7.1e-5, 7.1e-5])}
RATE = 500.0


def rows(model, z_acc_imu, z):  # 7 RMS rows
    r = np.sqrt(np.mean(z**2, axis=0))
    return np.array([np.sqrt(np.mean(z_acc_imu**2)), r[1], r[2], *r[3:7]])


def simulate(model, lqg, q, noise_std, seed=0):
    rng = np.random.default_rng(seed)
    n = q.shape[0]
    x = np.zeros(model.n_states)
    F = np.zeros(4)
    zs = np.empty((n, model.Cz.shape[0]))
    az = np.empty(n)
    if lqg is not None:
        lqg.reset()
    for k in range(n):
        y = model.C @ x + model.Dq @ q[k] + model.Df @ F
        az[k] = y[0]
        zs[k] = model.Cz @ x + model.Dz @ F
        F_next = np.zeros(4) if lqg is None else lqg.on_measurement(
            y + noise_std * rng.standard_normal(3), F)
        x = model.A @ x + model.Bq @ q[k] + model.Bf @ F
        F = F_next
    return rows(model, az, zs), float(np.max(np.abs(zs[:, 7:11])))


def evaluate(w, noise, preview, road="bumpy"):
    from tools.cmd_simulate import build_vehicle
    veh = build_vehicle("paper_sedan", None)
    p = veh.params
    model = physical_design_model(p, 1 / RATE)
    rd = (bumpy_road(rate_hz=RATE, wheelbase=p.wheelbase) if road == "bumpy"
          else iso_road("C", rate_hz=RATE, wheelbase=p.wheelbase, seed=0))
    lqg, rep = design_lqg(model, NOISE_STD[noise] ** 2, weights=w,
                          preview_speed=rd.speed_mps if preview else None)
    act, pk = simulate(model, lqg, rd.v, NOISE_STD[noise])
    pas, _ = simulate(model, None, rd.v, NOISE_STD[noise])
    return act / pas, pk, rep


def score(ratio, road="bumpy"):
    paper = np.array(PAPER_RATIOS[road])
    return max(ratio[0] / 0.22, ratio[1] / 0.110), float(np.max(ratio / paper))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--noise", default="paper")
    ap.add_argument("--preview", action="store_true")
    ap.add_argument("--road", default="bumpy")
    ap.add_argument("--search", type=int, default=0)
    a = ap.parse_args()
    base = default_weights(NOISE_STD[a.noise] ** 2)
    t = time.perf_counter()
    ratio, pk, rep = evaluate(base, a.noise, a.preview, a.road)
    print("base", np.round(ratio, 3).tolist(), "peak_mu", round(pk, 3), "mu_w", rep.weights.mu,
          "score", score(ratio, a.road), f"{time.perf_counter() - t:.1f}s")
    rng = np.random.default_rng(1)
    best = (score(ratio, a.road), base)
    for i in range(a.search):
        w0 = best[1]
        f = lambda: float(np.exp(rng.normal(0, 0.7)))  # noqa: E731
        w = replace(w0, acc=(w0.acc[0] * f(), w0.acc[1] * f(), w0.acc[2] * f()),
                    eta=w0.eta * f(), eta_rear_ratio=w0.eta_rear_ratio * f(),
                    mu_rear_ratio=w0.mu_rear_ratio * f(), force=w0.force * f(),
                    road_std=w0.road_std * f(), road_std_rear_ratio=w0.road_std_rear_ratio * f())
        try:
            ratio, pk, rep = evaluate(w, a.noise, a.preview, a.road)
        except ValueError as exc:
            print(i, "failed", exc)
            continue
        s = score(ratio, a.road)
        if pk < 0.95 and s < best[0]:
            best = (s, replace(w, mu=rep.weights.mu))
            print(i, "BEST", np.round(ratio, 3).tolist(), round(pk, 3), s, w, flush=True)
    print(json.dumps({"score": best[0], "weights": str(best[1])}))


if __name__ == "__main__":
    main()
