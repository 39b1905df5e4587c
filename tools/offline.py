"""Offline closed-loop runs for ``bench simulate --controller lqg|preview-lqg`` (lockstep, seeded).

1. Campaign: a :class:`controller.session.ControllerSession` (which never sees the truth) runs its
   noise calibration and multisine campaign on the true plant (``sim.plant.Plant`` with the run's
   IMU noise, seed and CG shift), identifies (grey-box or black-box) and designs its LQG. The
   campaign is open loop (the plan does not depend on the samples), so the plant runs it as one
   batch (``Plant.run``: the same numbers as tick-by-tick, which the plant guarantees) and the
   session is then fed every sample in order; its commands are checked against what the plant
   was given.
2. Road test: a fresh plant from rest, same noise profile and seed, in true lockstep: the
   session answers sample ``k`` with the forces for tick ``k+1``.
3. Passive run on the same road and seed, and the **oracle**: the same design procedure applied to
   the true model (``plant.params``) with the same sensor calibration, on the same road and seed.

This module has the truth; ``controller/`` never does.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.design import (
    Lqg,
    blackbox_design_model,
    design_lqg,
    physical_design_model,
)
from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig
from sim.metrics import trace_metrics
from sim.plant import Plant, PlantTrace
from sim.roads import Road
from sim.vehicle import VehicleParams
from tools.limits import limits_summary

FloatArray = NDArray[np.float64]


def nrmse_percent(y: FloatArray, yhat: FloatArray) -> list[float]:
    """``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` per column."""
    y = np.asarray(y, dtype=float)
    e = np.linalg.norm(y - yhat, axis=0)
    d = np.linalg.norm(y - y.mean(axis=0), axis=0)
    return [float(v) for v in 100.0 * (1.0 - e / np.where(d > 0, d, 1.0))]


def _truth_outputs(trace: PlantTrace) -> FloatArray:
    """Noise-free ``[az (gravity removed, at the IMU), pitch rate q, roll rate p]``, (N, 3)."""
    return np.column_stack([trace.az_imu, trace.imu_truth[:, 4], trace.imu_truth[:, 3]])


def run_campaign(session: ControllerSession, plant: Plant) -> int:
    """Drive ``session`` through its campaign on ``plant``; return the ticks it took."""
    plan = session.plan
    n = plan.n_samples + 1
    U = np.zeros((n, 8))
    U[1:] = plan.inputs()  # tick 0 has the session's initial (zero) command
    trace = plant.run(U[:, :4], U[:, 4:])
    imu = trace.imu
    for k in range(n):
        cmd = session.on_sample(k, imu[k])
        if session.phase not in ("calibrating", "exciting"):
            break
        if k + 1 < n and not (np.array_equal(cmd.forces, U[k + 1, 4:])
                              and np.allclose(cmd.post_vel, U[k + 1, :4])):
            raise RuntimeError(f"session command for tick {k + 1} differs from the plan")
    while session.phase in ("identifying", "designing"):
        k += 1
        session.on_sample(k, imu[-1])
    if session.phase != "closed_loop":
        raise RuntimeError(f"controller ended in phase {session.phase!r}: {session.error}")
    return session.campaign_ticks


def road_test(session: ControllerSession, plant: Plant, road: Road) -> tuple[PlantTrace,
                                                                            FloatArray]:
    """Lockstep closed loop over ``road``; returns the plant trace and the output estimates."""
    plant.reset()
    session.restart_closed_loop()
    session.recording = True
    forces = np.zeros(4)
    for k in range(road.v.shape[0]):
        y = plant.tick(road.v[k], forces)
        forces = session.on_sample(k, y).forces
    session.recording = False
    est = np.array([e for _, e in session.record])
    return plant.trace(), est


def oracle_lqg(plant: Plant, session: ControllerSession) -> Lqg:
    """The same design procedure on the true model with the same sensor calibration."""
    cfg = session.config
    assert session.calibration is not None
    dt = 1.0 / cfg.rate_hz
    if cfg.method == "black-box":
        true = physical_design_model(plant.params, dt)
        model = blackbox_design_model(true.A, np.hstack([true.Bq, true.Bf]), true.C,
                                      np.hstack([true.Dq, true.Df]), dt, cfg.nominal.wheelbase)
    else:
        model = physical_design_model(plant.params, dt)
    lqg, _ = design_lqg(model, session.calibration.variance, method=cfg.method,
                        weights=cfg.weights, force_limit=cfg.force_limit, nominal=cfg.nominal,
                        preview_speed=cfg.preview_speed)
    return lqg


def _validation_fit(session: ControllerSession, trace: PlantTrace) -> list[float]:
    """The identified model against fresh data (the passive road run): NRMSE per output, %."""
    assert session.identified is not None
    m = session.identified.model
    q = trace.q
    x = np.zeros(m.n_states)
    yhat = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        yhat[k] = m.C @ x + m.Dq @ q[k]
        x = m.A @ x + m.Bq @ q[k]
    return nrmse_percent(_truth_outputs(trace), yhat)


def run_controlled(args: argparse.Namespace, vehicle: VehicleParams, road: Road) -> dict[str, Any]:
    """The whole offline pipeline; returns the JSON fields of issue 3.

    Parameters
    ----------
    args : argparse.Namespace
        ``rate``, ``seed``, ``imu_noise``, ``cg_shift``, ``method``, ``controller``; optional
        ``force_limit`` (N, default 5000) and ``campaign_periods`` (multisine periods, default 6).
    vehicle : VehicleParams
        The vehicle file (nominal; the plant applies the CG shift to make the truth).
    road : Road
    """
    t0 = time.perf_counter()
    rate = float(args.rate)
    seed = int(getattr(args, "seed", 0))
    method = getattr(args, "method", "grey-box") or "grey-box"
    noise = getattr(args, "imu_noise", None)
    cg_shift = float(getattr(args, "cg_shift", 0.0) or 0.0)
    limit = float(getattr(args, "force_limit", 5000.0) or 5000.0)
    controller = getattr(args, "controller", "lqg")
    if controller not in ("lqg", "preview-lqg"):
        raise ValueError(f"controller {controller!r}: expected 'lqg' or 'preview-lqg'")
    plant = Plant(vehicle, rate_hz=rate, imu_noise=noise, seed=seed, cg_shift=cg_shift)
    config = SessionConfig(rate_hz=rate, method=method, nominal=vehicle.params,
                           force_limit=limit,
                           preview_speed=road.speed_mps if controller == "preview-lqg" else None)
    periods = getattr(args, "campaign_periods", None)
    plan = (multisine_plan(rate, seed=seed) if periods is None
            else multisine_plan(rate, seed=seed, n_periods=int(periods)))
    session = ControllerSession(config, plan)
    campaign_ticks = run_campaign(session, plant)
    t_ident = time.perf_counter()

    active, est = road_test(session, plant, road)
    passive = Plant(vehicle, rate_hz=rate, imu_noise=noise, seed=seed, cg_shift=cg_shift)
    passive_trace = passive.run(road.v)
    oracle_session = ControllerSession(config, session.plan)
    oracle_session.calibration = session.calibration
    oracle_session.engage(oracle_lqg(plant, session))
    oracle, _ = road_test(oracle_session, plant, road)

    ident = session.identified
    assert ident is not None
    identification: dict[str, Any] = {
        "method": method,
        "fit_percent": _validation_fit(session, passive_trace),
        "order": ident.order,
        "hankel_singular_values": [float(v) for v in ident.hankel_singular_values],
        "campaign_s": campaign_ticks / rate,
        "observer_accuracy_percent": nrmse_percent(_truth_outputs(active), est),
    }
    if ident.greybox is not None:
        identification["parameters"] = ident.greybox.table()
        identification["jacobian_condition"] = ident.greybox.jacobian_condition
        identification["fit_time_s"] = ident.greybox.fit_time_s
    report = session.report
    metrics = trace_metrics(active, plant.params, rate)
    passive_metrics = trace_metrics(passive_trace, plant.params, rate)
    return {
        "controller": controller,
        "metrics": metrics,
        "passive_metrics": passive_metrics,
        "limits": limits_summary(active, plant.params, metrics, passive_metrics, road.name),
        "oracle_metrics": trace_metrics(oracle, plant.params, rate),
        "identification": identification,
        "design": None if report is None else {
            "deflection_weight": report.weights.mu, "force_weight": report.weights.force,
            "design_peak_mu": report.peak_mu, "design_peak_force_n": report.peak_force_n,
        },
        "wall_time_s": {"campaign_and_identification": t_ident - t0,
                        "total": time.perf_counter() - t0},
    }


def run_with_model(args: argparse.Namespace, vehicle: VehicleParams, road: Road,
                   model: str | Path) -> dict[str, Any]:
    """The road test with a saved controller (``bench simulate --model``), no identification.

    The controller is :meth:`ControllerSession.from_model` of ``model`` (what ``bench control
    --model`` runs), restarted from rest at tick 0 like the bus controller at a road test's
    first status; the plant, road and seed are those of the run. Returns the same fields as
    :func:`run_controlled` (the oracle uses the model's noise calibration), ``identification``
    naming the model.
    """
    t0 = time.perf_counter()
    rate = float(args.rate)
    seed = int(getattr(args, "seed", 0))
    noise = getattr(args, "imu_noise", None)
    cg_shift = float(getattr(args, "cg_shift", 0.0) or 0.0)
    limit = float(getattr(args, "force_limit", 5000.0) or 5000.0)
    method = getattr(args, "method", "grey-box") or "grey-box"
    config = SessionConfig(rate_hz=rate, method=method, nominal=vehicle.params,
                           force_limit=limit)
    session = ControllerSession.from_model(model, config)
    plant = Plant(vehicle, rate_hz=rate, imu_noise=noise, seed=seed, cg_shift=cg_shift)
    active, est = road_test(session, plant, road)
    passive_trace = Plant(vehicle, rate_hz=rate, imu_noise=noise, seed=seed,
                          cg_shift=cg_shift).run(road.v)
    oracle_session = ControllerSession(config, plan=None)
    oracle_session.calibration = session.calibration
    oracle_session.engage(oracle_lqg(plant, session))
    oracle, _ = road_test(oracle_session, plant, road)
    metrics = trace_metrics(active, plant.params, rate)
    passive_metrics = trace_metrics(passive_trace, plant.params, rate)
    return {
        "controller": "lqg",
        "metrics": metrics,
        "passive_metrics": passive_metrics,
        "limits": limits_summary(active, plant.params, metrics, passive_metrics, road.name),
        "oracle_metrics": trace_metrics(oracle, plant.params, rate),
        "identification": {"model": str(model), "method": method,
                           "observer_accuracy_percent": nrmse_percent(_truth_outputs(active),
                                                                      est)},
        "wall_time_s": {"total": time.perf_counter() - t0},
    }
