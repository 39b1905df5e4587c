"""The look-ahead controller: per-tick compute and how it degrades -> bench/results/lookahead.json.

One offline campaign identifies the sedan (realistic IMU, seed 0) and saves its model; every
case then runs ``--controller lookahead`` and the plain LQG from that model in lockstep
(:func:`tools.offline.controlled_road_test`, the sensor's frames encoded and decoded). Reported:

* ``tick_us``: the controller's work per tick (``on_sample`` plus ``on_lookahead``), p50 / p99
  / max in microseconds of wall and of thread CPU time against the 2000 us tick at 500 Hz,
  and the LQG's for reference (tick 0 with its approach profile left out);
* ``cases``: the 7 RMS ratios to passive and worst / paper of both controllers on the bumpy
  road and ISO C, at the sensor's defaults and with one setting changed: the distance L
  (2.5-15 m), the noise sigma (0-10 mm), the speed (10-30 m/s bumpy, 5-20 m/s ISO C), the
  latency and the dropout;
* ``figure``: bench/results/lookahead.png, worst / paper against L, sigma and speed.

Timing is of this host (shared, loaded); the numbers are deterministic for the seed.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from bench_suite import write_result
from controller.api import ControllerSetup
from controller.lookahead import LookaheadController
from controller.lqg_controller import LqgController
from sim.lookahead import LookaheadConfig
from sim.metrics import trace_metrics
from sim.plant import Plant
from sim.roads import make_road
from sim.vehicle import resolve_vehicle
from tools.limits import limits_summary
from tools.offline import controlled_road_test, controller_campaign

RESULTS = Path(__file__).resolve().parent.parent / "bench" / "results"
DEFAULT = LookaheadConfig()
SWEEPS: dict[str, list[float]] = {
    "distance_m": [2.5, 5.0, 10.0, 15.0],
    "sigma_m": [0.0, 0.001, 0.003, 0.01],
    "latency_s": [0.0, 0.02, 0.1],
    "dropout": [0.0, 0.01, 0.1],
}
SPEEDS = {"bumpy": [10.0, 20.0, 30.0], "iso-C": [5.0, 10.0, 20.0]}


class _Timed:
    """Wraps a controller and times each call the loop makes."""

    def __init__(self, ctrl: Any) -> None:
        self.ctrl, self.t = ctrl, [0.0, 0.0]
        self.samples: list[float] = []
        self.cpu: list[float] = []
        if hasattr(ctrl, "on_lookahead"):
            self.on_lookahead = self._lookahead

    def new_sequence(self, kind: str) -> None:
        self.ctrl.new_sequence(kind)

    def on_sample(self, k: int, imu: np.ndarray) -> Any:
        if k > 1:  # tick 0's time holds the approach profile's 40 frames
            self.samples.append(self.t[0])
            self.cpu.append(self.t[1])
        t0, c0 = time.perf_counter(), time.thread_time()
        out = self.ctrl.on_sample(k, imu)
        self.t = [time.perf_counter() - t0, time.thread_time() - c0]
        return out

    def _lookahead(self, k: int, sample: Any) -> None:
        t0, c0 = time.perf_counter(), time.thread_time()
        self.ctrl.on_lookahead(k, sample)
        self.t[0] += time.perf_counter() - t0
        self.t[1] += time.thread_time() - c0

    def on_missing(self, k: int) -> Any:
        return self.ctrl.on_missing(k)


def _model(vehicle: Any, path: Path) -> Path:
    plant = Plant(vehicle, rate_hz=500.0, imu_noise="realistic", seed=0)
    ctrl = LqgController(ControllerSetup(nominal=vehicle.params, offline=True))
    controller_campaign(ctrl, plant)
    ctrl.save_model(str(path))
    return path


def run_case(vehicle: Any, model: Path, road_name: str, speed: float,
             sensor: LookaheadConfig, timed: bool = False) -> dict[str, Any]:
    """Both controllers on one road with one sensor setting."""
    road = make_road(road_name, speed, wheelbase=vehicle.params.wheelbase)
    plant = Plant(vehicle, rate_hz=500.0, imu_noise="realistic", seed=0)
    passive = trace_metrics(Plant(vehicle, rate_hz=500.0, imu_noise="realistic", seed=0)
                            .run(road.v), plant.params, 500.0)
    setup = ControllerSetup(nominal=vehicle.params, offline=True, model=model, speed_mps=speed)
    out: dict[str, Any] = {"road": road_name, "speed_mps": speed, "sensor": vars(sensor)}
    for name, ctrl in (("lookahead", LookaheadController(setup)), ("lqg", LqgController(setup))):
        wrapped = _Timed(ctrl)
        trace = controlled_road_test(wrapped, plant, road, sensor, 0)  # type: ignore[arg-type]
        m = trace_metrics(trace, plant.params, 500.0)
        lim = limits_summary(trace, plant.params, m, passive, road_name)
        out[name] = {"ratios": [round(r, 4) for r in lim["ratios"]],
                     "worst_over_paper": round(lim["worst_over_paper"], 4),
                     "peak_mu": round(max(m["peak_mu"]), 4),
                     "peak_force_n": round(float(np.max(np.abs(trace.forces))), 1)}
        if timed:
            us, cpu = 1e6 * np.asarray(wrapped.samples), 1e6 * np.asarray(wrapped.cpu)
            out[name]["tick_us"] = {
                "p50": round(float(np.percentile(us, 50)), 1),
                "p99": round(float(np.percentile(us, 99)), 1), "max": round(float(us.max()), 1),
                "cpu_p50": round(float(np.percentile(cpu, 50)), 1),
                "cpu_p99": round(float(np.percentile(cpu, 99)), 1),
                "cpu_max": round(float(cpu.max()), 1)}
    return out


def _figure(cases: list[dict[str, Any]], path: Path) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, (key, label, scale) in zip(axes, (("distance_m", "look-ahead L (m)", 1.0),
                                              ("sigma_m", "noise sigma (mm)", 1e3),
                                              ("speed_mps", "speed (m/s)", 1.0)), strict=True):
        for road, style in (("bumpy", "o-"), ("iso-C", "s--")):
            rows = [c for c in cases if c["road"] == road and c.get("sweep") == key]
            rows.sort(key=lambda c: c["x"])
            ax.plot([c["x"] * scale for c in rows],
                    [c["lookahead"]["worst_over_paper"] for c in rows], style, label=road)
            ax.plot([c["x"] * scale for c in rows], [c["lqg"]["worst_over_paper"] for c in rows],
                    style, alpha=0.35, label=f"{road}, LQG")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xlabel(label)
        ax.set_ylabel("worst row / paper")
    axes[0].legend(fontsize=7)
    fig.suptitle("look-ahead preview LQG, sedan, realistic IMU, 5 kN")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def run() -> dict[str, Any]:
    vehicle = resolve_vehicle("paper_sedan").with_noise("realistic")
    RESULTS.mkdir(parents=True, exist_ok=True)
    model = _model(vehicle, RESULTS / "lookahead_model.npz")
    base = {r: run_case(vehicle, model, r, SPEEDS[r][1], DEFAULT, timed=True)
            for r in ("bumpy", "iso-C")}
    cases: list[dict[str, Any]] = []
    for road in ("bumpy", "iso-C"):
        for key, values in SWEEPS.items():
            for x in values:
                c = (base[road] if x == getattr(DEFAULT, key)
                     else run_case(vehicle, model, road, SPEEDS[road][1],
                                   replace(DEFAULT, **{key: x})))
                cases.append({**c, "sweep": key, "x": x})
        for v in SPEEDS[road]:
            c = base[road] if v == SPEEDS[road][1] else run_case(vehicle, model, road, v, DEFAULT)
            cases.append({**c, "sweep": "speed_mps", "x": v})
    model.unlink(missing_ok=True)
    return {"tick_budget_us": 2000.0,
            "tick_us": {r: {n: base[r][n]["tick_us"] for n in ("lookahead", "lqg")}
                        for r in base},
            "defaults": {r: {n: base[r][n] for n in ("lookahead", "lqg")} for r in base},
            "cases": cases, "figure": _figure(cases, RESULTS / "lookahead.png")}


if __name__ == "__main__":
    print(write_result("lookahead", run()))
