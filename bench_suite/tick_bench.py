"""Per-tick compute of every causal controller: ``python -m bench_suite tick``.

-> bench/results/tick.json. The sedan's designs on its true model (the identified ones have
the same sizes): the LQG (14 states), the preview LQG (148 states at 20 m/s), the full-state
LQR. Each runs the bumpy road in closed loop on the plant (so the 5 kN limit binds on some
ticks, where the H-metric projection adds work); only the controller's call is timed, in wall
and in thread CPU time. Goal: every call's CPU time within the 2 ms tick at 500 Hz. Wall times
on a shared host hold its preemptions: compare ratios within one run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.calibration import calibrate
from controller.design import Lqg, design_lqg, physical_design_model
from controller.fullstate import design_full_state
from controller.session import IMU_OUTPUTS
from fullcar import continuous_model, warp_free
from sim.plant import Plant
from tools.cmd_simulate import build_road, build_vehicle

RATE_HZ = 500.0
BUDGET_US = 1e6 / RATE_HZ


def _time_loop(plant: Plant, q: NDArray[np.float64],
               step: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]],
               limit: float) -> dict[str, Any]:
    plant.reset()
    F = np.zeros(4)
    us = np.empty(q.shape[0])
    cpu = np.empty(q.shape[0])
    saturated = 0
    for k in range(q.shape[0]):
        y = plant.tick(q[k], F)
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        F = step(y, F)
        cpu[k] = (time.thread_time_ns() - c0) / 1e3
        us[k] = (time.perf_counter_ns() - t0) / 1e3
        saturated += int(np.max(np.abs(F)) >= limit * (1 - 1e-9))
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()), "over_budget": int(np.sum(us > BUDGET_US)),
            "cpu_p50_us": float(np.percentile(cpu, 50)),
            "cpu_p99_us": float(np.percentile(cpu, 99)), "cpu_max_us": float(cpu.max()),
            "cpu_over_budget": int(np.sum(cpu > BUDGET_US)),
            "saturated_ticks": saturated, "ticks": int(q.shape[0])}


def run() -> dict[str, Any]:
    vehicle = build_vehicle("paper_sedan", None)
    plant = Plant(vehicle, RATE_HZ, seed=0)
    p = plant.params
    cal = calibrate(plant.run(np.zeros((1000, 4))).imu[:, list(IMU_OUTPUTS)])
    model = physical_design_model(p, 1.0 / RATE_HZ)
    road = build_road("bumpy", None, None, vehicle, RATE_HZ, 0)
    out: dict[str, Any] = {"budget_us": BUDGET_US}
    idx = list(IMU_OUTPUTS)
    for name, speed in (("lqg", None), ("preview-lqg", road.speed_mps)):
        lqg, _ = design_lqg(model, cal.variance, preview_speed=speed)
        lqg.reset()

        def step(y: NDArray[np.float64], F: NDArray[np.float64],
                 lqg: Lqg = lqg) -> NDArray[np.float64]:
            return lqg.on_measurement(y[idx] - cal.bias, F)

        out[name] = _time_loop(plant, road.v, step, lqg.force_limit)
        out[name]["states"] = lqg.kf.n_states
    reg = design_full_state(model)
    V = warp_free(*continuous_model(p), p)[2]
    out["full-state-lqr"] = _time_loop(plant, road.v,
                                       lambda y, F: reg.command(V.T @ plant.s[:15]),
                                       reg.force_limit)
    # the CPU time of the call (the wall time also holds the host's preemptions)
    out["within_budget"] = all(out[c]["cpu_over_budget"] == 0
                               for c in ("lqg", "preview-lqg", "full-state-lqr"))
    return out


if __name__ == "__main__":
    import json

    from bench_suite import write_result

    result = run()
    print(json.dumps(result, indent=1))
    print(write_result("tick", result))
