"""The ladder of limits: the `bench simulate` rungs that need the truth, and their summary.

Rungs that need the truth (so offline only, beside the product's LQG and preview LQG):

* ``clairvoyant``: one QP over the whole run (:mod:`controller.clairvoyant`), road known in
  advance, true model and state, force and rattle-space bounds hard, the LQR's objective
  (:data:`LQR_W`, :data:`LQR_RF`): a lower bound on that objective for any design within the
  same bounds;
* ``clairvoyant-minimax``: the same program minimising the worst of the 7 RMS rows against the
  paper's ratios (a lower bound on worst / paper);
* ``full-state-lqr``: the LQG's regulator (same cost, same rattle-space search, same saturation)
  on the true model, fed the true state at every tick (:mod:`controller.fullstate`).

Every controlled run (these and ``tools.offline``'s) reports :func:`limits_summary`: the 7 RMS
ratios to passive (heave at the IMU, pitch, roll, tyre loads 1-4), worst / paper (the largest of
the ratios each divided by the paper's; < 1 beats the paper on all 7) and the objective cost of
the ``clairvoyant`` rung on its trajectory. Only glue is written here.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.clairvoyant import objective_cost, qp_model, solve_clairvoyant
from controller.design import physical_design_model
from controller.fullstate import design_full_state
from controller.weights import DesignWeights
from fullcar import FullCarParams, continuous_model, warp_free
from fullcar.paper import paper_row_ratios, rms_rows
from sim.metrics import trace_metrics
from sim.plant import Plant, PlantTrace
from sim.roads import Road
from sim.vehicle import VehicleParams
from tools.errors import BenchError

FloatArray = NDArray[np.float64]
CONTROLLERS = ("full-state-lqr", "clairvoyant", "clairvoyant-minimax")
ROW_LABELS = ("heave", "pitch", "roll", "eta1", "eta2", "eta3", "eta4")
_W = DesignWeights()
#: The objective's output weights on ``[zdd, thdd, phdd, eta1-4, mu1-4]``: the LQR's
#: acceleration and tyre-load weights; the rattle space is a hard bound instead of a weight.
LQR_W = np.array([*_W.acc, *[_W.eta] * 4, *[0.0] * 4])
#: The objective's force weights, per N^2 (the LQR's, per kN^2 x 1e-6).
LQR_RF = np.full(4, _W.force * 1e-6)


def trace_outputs(trace: PlantTrace, p: FullCarParams) -> FloatArray:
    """The objective's outputs ``[zdd, thdd, phdd (CG), eta1-4, mu1-4]`` of a trace, (N, 11)."""
    loads = np.asarray(p.static_wheel_loads())
    return np.hstack([trace.acc_cg, p.kt * trace.tyre_defl / loads, trace.susp_defl / p.zmax])


def limits_summary(trace: PlantTrace, p: FullCarParams, active: dict[str, Any],
                   passive: dict[str, Any], road: str) -> dict[str, Any]:
    """Ratios to passive, worst / paper and the objective cost of one run."""
    ratios = rms_rows(active) / rms_rows(passive)
    return {
        "rows": ROW_LABELS, "ratios": [float(v) for v in ratios],
        "worst_over_paper": float(np.max(ratios / paper_row_ratios(road))),
        "objective_cost": objective_cost(trace_outputs(trace, p), trace.forces, LQR_W, LQR_RF),
    }


def _full_state_run(plant: Plant, road: Road, limit: float) -> tuple[PlantTrace, dict[str, Any]]:
    p = plant.params
    model = physical_design_model(p, plant.dt)
    reg = design_full_state(model, force_limit=limit)
    V = warp_free(*continuous_model(p), p)[2]  # x_warp-free = V' x
    plant.reset()
    F = np.zeros(4)
    for k in range(road.v.shape[0]):
        plant.tick(road.v[k], F)
        F = reg.command(V.T @ plant.s[:15])
    return plant.trace(), {"deflection_weight": reg.weights.mu, "design_peak_mu": reg.peak_mu}


def _clairvoyant_run(plant: Plant, road: Road, limit: float, objective: str,
                     passive: dict[str, Any]) -> tuple[PlantTrace, dict[str, Any]]:
    model = qp_model(plant.params, plant.dt)
    scale = 1.0 / (rms_rows(passive) * paper_row_ratios(road.name))
    res = solve_clairvoyant(model, road.v, objective=objective, W=LQR_W, Rf=LQR_RF,
                            row_scale=scale, force_limit=limit)
    if res.status not in ("Solved", "AlmostSolved"):  # AlmostSolved: Clarabel's reduced tolerances
        raise BenchError(f"--controller {objective_name(objective)}: the solver ended with "
                         f"status {res.status} (expected Solved; is the force limit "
                         f"{limit:g} N too small to keep the rattle space?)")
    trace = plant.run(road.v, res.forces)
    return trace, {"objective": objective, "optimum": res.objective, "status": res.status,
                   "solve_time_s": res.solve_time_s, "solve_cpu_s": res.solve_cpu_s,
                   "iterations": res.iterations,
                   "n_variables": res.n_variables}


def objective_name(objective: str) -> str:
    """The controller name of a clairvoyant objective."""
    return "clairvoyant-minimax" if objective == "minimax" else "clairvoyant"


def run_limit(args: argparse.Namespace, vehicle: VehicleParams, road: Road) -> dict[str, Any]:
    """One rung that needs the truth on ``road``; the JSON fields of ``bench simulate``.

    Parameters
    ----------
    args : argparse.Namespace
        ``controller`` (one of :data:`CONTROLLERS`), ``rate``, ``seed``, ``imu_noise``,
        ``cg_shift``, ``force_limit`` (N).
    vehicle : VehicleParams
        Nominal; the plant applies the CG shift, and these rungs use the plant's truth.
    road : Road
    """
    t0 = time.perf_counter()
    controller = args.controller
    if controller not in CONTROLLERS:
        raise ValueError(f"controller {controller!r}: expected one of {', '.join(CONTROLLERS)}")
    limit = float(getattr(args, "force_limit", 5000.0) or 5000.0)
    plant = Plant(vehicle, rate_hz=float(args.rate), imu_noise=getattr(args, "imu_noise", None),
                  seed=int(getattr(args, "seed", 0)),
                  cg_shift=float(getattr(args, "cg_shift", 0.0) or 0.0))
    passive = trace_metrics(plant.run(road.v), plant.params, plant.rate_hz)
    if controller == "full-state-lqr":
        trace, design = _full_state_run(plant, road, limit)
    else:
        objective = "minimax" if controller == "clairvoyant-minimax" else "lqr"
        trace, design = _clairvoyant_run(plant, road, limit, objective, passive)
    metrics = trace_metrics(trace, plant.params, plant.rate_hz)
    return {
        "controller": controller, "metrics": metrics, "passive_metrics": passive,
        "limits": limits_summary(trace, plant.params, metrics, passive, road.name),
        "design": design, "wall_time_s": {"total": time.perf_counter() - t0},
    }


def limits_line(result: dict[str, Any]) -> str | None:
    """One line for the console: worst / paper, objective cost, solve time (if any)."""
    lim = result.get("limits")
    if not lim:
        return None
    line = (f"worst/paper {lim['worst_over_paper']:.3f}, objective cost "
            f"{lim['objective_cost']:.4g}")
    design = result.get("design") or {}
    if "solve_time_s" not in design:
        return line
    return (f"{line}, solved in {design['solve_time_s']:.1f} s "
            f"({design['solve_cpu_s']:.1f} s CPU)")
