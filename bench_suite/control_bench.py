"""The LQG goals: ``python -m bench_suite.control_bench`` -> bench/results/control.json.

For each case, ``tools.offline.run_controlled`` (campaign, identification, design, road test,
passive and oracle runs). Reported per case: the 7 RMS rows of Table 2 (heave, pitch, roll
accelerations, 4 tyre loads) as active/passive ratios and as active/oracle ratios, peak_mu,
peak force, how many rows beat the paper's ratios, identification figures and wall time.
Goals: realistic IMU, both paper roads, every RMS row within 3% of the oracle and peak_mu < 1
(sedan, light car, SUV); paper noise, bumpy: heave ratio <= 0.22, pitch <= 0.110; CG shifted 20%:
observer output estimate >= 95% accurate.
"""

from __future__ import annotations

import time
from typing import Any

from bench_suite import write_result
from fullcar.paper import paper_row_ratios
from tools.cmd_simulate import build_road, build_vehicle
from tools.offline import run_controlled

#: Table 2 active/passive ratios (zddot, thetaddot, phiddot, eta1..4) per road.
PAPER_RATIOS = {road: paper_row_ratios(road).tolist() for road in ("bumpy", "iso-C")}
ROWS = ("rms_zddot_m", "rms_thetaddot", "rms_phiddot", "eta1", "eta2", "eta3", "eta4")
CASES: list[dict[str, Any]] = [
    *({"vehicle": v, "road": r, "imu_noise": "realistic"} for v in ("paper_sedan", "light_car",
                                                                     "suv")
      for r in ("bumpy", "iso-C")),
    {"vehicle": "paper_sedan", "road": "bumpy", "imu_noise": "paper"},
    {"vehicle": "paper_sedan", "road": "iso-C", "imu_noise": "paper"},
    {"vehicle": "paper_sedan", "road": "bumpy", "imu_noise": "realistic", "cg_shift": 0.2},
    {"vehicle": "paper_sedan", "road": "bumpy", "imu_noise": "realistic", "method": "black-box"},
    *({"vehicle": "paper_sedan", "road": r, "imu_noise": n, "controller": "preview-lqg"}
      for n in ("realistic", "paper") for r in ("bumpy", "iso-C")),
]


def _rows(m: dict[str, Any]) -> list[float]:
    return [m["rms_zddot_m"], m["rms_thetaddot"], m["rms_phiddot"], *m["rms_eta"]]


def run_case(case: dict[str, Any], seed: int = 0) -> dict[str, Any]:
    vehicle = build_vehicle(case["vehicle"], None)
    road = build_road(case["road"], None, None, vehicle, 500.0, seed)
    t0 = time.perf_counter()
    out = run_controlled(vehicle, road, case.get("controller", "lqg"), rate_hz=500.0, seed=seed,
                         imu_noise=case["imu_noise"], cg_shift=case.get("cg_shift", 0.0),
                         method=case.get("method", "grey-box"))
    wall = time.perf_counter() - t0
    act, pas, orc = (_rows(out[k]) for k in ("metrics", "passive_metrics", "oracle_metrics"))
    ratio = [a / p for a, p in zip(act, pas, strict=True)]
    vs_oracle = [a / o for a, o in zip(act, orc, strict=True)]
    paper = PAPER_RATIOS.get(case["road"])
    ident = out["identification"]
    params = ident.get("parameters", {})
    return {
        **case,
        "ratio_to_passive": dict(zip(ROWS, ratio, strict=True)),
        "oracle_ratio_to_passive": dict(zip(ROWS, [o / p for o, p in zip(orc, pas, strict=True)],
                                            strict=True)),
        "active_over_oracle": dict(zip(ROWS, vs_oracle, strict=True)),
        "worst_active_over_oracle_pct": 100 * max(abs(v - 1) for v in vs_oracle),
        "peak_mu": max(out["metrics"]["peak_mu"]),
        "oracle_peak_mu": max(out["oracle_metrics"]["peak_mu"]),
        "peak_force_n": out["metrics"]["peak_force_n"],
        "rows_beating_paper": None if paper is None else sum(
            r <= p for r, p in zip(ratio, paper, strict=True)),
        "fit_percent": ident["fit_percent"],
        "observer_accuracy_percent": ident["observer_accuracy_percent"],
        "campaign_s": ident["campaign_s"],
        "order": ident["order"],
        "jacobian_condition": ident.get("jacobian_condition"),
        "parameters": params,
        "wall_s": wall,
    }


def run() -> dict[str, Any]:
    results = [run_case(c) for c in CASES]
    lqg = [r for r in results if r.get("controller", "lqg") == "lqg"]
    realistic = [r for r in lqg if r["imu_noise"] == "realistic"
                 and r.get("method", "grey-box") == "grey-box" and not r.get("cg_shift")]
    paper_bumpy = next(r for r in lqg if r["imu_noise"] == "paper" and r["road"] == "bumpy")
    cg = next(r for r in results if r.get("cg_shift"))
    summary = {
        "realistic_worst_row_vs_oracle_pct": max(r["worst_active_over_oracle_pct"]
                                                 for r in realistic),
        "realistic_max_peak_mu": max(r["peak_mu"] for r in realistic),
        "paper_noise_bumpy_heave_ratio": paper_bumpy["ratio_to_passive"]["rms_zddot_m"],
        "paper_noise_bumpy_pitch_ratio": paper_bumpy["ratio_to_passive"]["rms_thetaddot"],
        "cg_shift_20pct_observer_accuracy_min_pct": min(cg["observer_accuracy_percent"]),
        "max_wall_s": max(r["wall_s"] for r in results),
    }
    return {"summary": summary, "cases": results}


if __name__ == "__main__":
    path = write_result("control", run())
    print(path)
