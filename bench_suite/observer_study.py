"""Observer study (not a test): output-estimate accuracy against the observer's road model.

``python -m bench_suite.observer_study [--cg-shift F] [--lr-corr R ...] [--road-std S ...]``

For each car (sedan, light car, SUV) and IMU noise profile: one offline campaign on the
simulated plant (``tools.offline.run_campaign``), then for every observer setting the oracle
design (``tools.offline.oracle_lqg``: the same procedure on the true model, so the
identification's error is out of the picture) in closed loop on the bumpy road and ISO C. It
reports ``observer_accuracy_percent`` (NRMSE of the filtered ``[az, q, p]`` against their
noise-free truth) and the 7 Table 2 RMS rows as ratios to passive, with peak_mu. Writes
``bench/results/observer_study.json``; docs/control.md quotes it.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.design import TUNED_WEIGHTS
from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig
from sim.metrics import trace_metrics
from sim.plant import Plant
from sim.roads import make_road
from tools.cmd_simulate import build_vehicle
from tools.offline import _truth_outputs, nrmse_percent, oracle_lqg, road_test, run_campaign

RATE = 500.0
ROWS = ("rms_zddot_m", "rms_thetaddot", "rms_phiddot")


def ratios(active: dict[str, Any], passive: dict[str, Any]) -> list[float]:
    """The 7 Table 2 RMS rows, active / passive."""
    out = [active[k] / passive[k] for k in ROWS]
    out += list(np.asarray(active["rms_eta"]) / np.asarray(passive["rms_eta"]))
    return [round(float(x), 4) for x in out]


def study(vehicle: str, noise: str, cg_shift: float, settings: list[tuple[float, float]]
          ) -> list[dict[str, Any]]:
    veh = build_vehicle(vehicle, noise)
    plant = Plant(veh, rate_hz=RATE, imu_noise=noise, seed=0, cg_shift=cg_shift)
    cfg = SessionConfig(rate_hz=RATE, method="grey-box", nominal=veh.params)
    session = ControllerSession(cfg, multisine_plan(RATE, seed=0))
    run_campaign(session, plant)
    out = []
    for road_name in ("bumpy", "iso-C"):
        road = make_road(road_name)
        passive = trace_metrics(plant.run(road.v), plant.params, RATE)
        for road_std, corr in settings:
            w = replace(TUNED_WEIGHTS, road_std=road_std, road_lr_corr=corr)
            oracle = ControllerSession(replace(cfg, weights=w), session.plan)
            oracle.calibration = session.calibration
            oracle.engage(oracle_lqg(plant, oracle))
            trace, est = road_test(oracle, plant, road)
            m = trace_metrics(trace, plant.params, RATE)
            out.append({"vehicle": vehicle, "noise": noise, "road": road_name,
                        "cg_shift": cg_shift, "road_std": road_std, "lr_corr": corr,
                        "observer_accuracy_percent":
                            [round(x, 2) for x in nrmse_percent(_truth_outputs(trace), est)],
                        "ratios": ratios(m, passive),
                        "peak_mu": round(float(np.max(m["peak_mu"])), 3)})
            print(json.dumps(out[-1]), flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cg-shift", type=float, default=0.0)
    ap.add_argument("--road-std", type=float, nargs="+", default=[0.3])
    ap.add_argument("--lr-corr", type=float, nargs="+", default=[0.0, 0.8])
    ap.add_argument("--vehicles", nargs="+", default=["paper_sedan", "light_car", "suv"])
    ap.add_argument("--noise", nargs="+", default=["realistic", "paper"])
    ap.add_argument("--out", default="bench/results/observer_study.json")
    args = ap.parse_args(argv)
    settings = [(s, c) for s in args.road_std for c in args.lr_corr]
    t0 = time.perf_counter()
    results = [r for v in args.vehicles for n in args.noise
               for r in study(v, n, args.cg_shift, settings)]
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"results": results, "wall_s": time.perf_counter() - t0},
                               indent=1), encoding="utf-8")
    print(f"observer study: {len(results)} runs -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
