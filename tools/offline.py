"""Offline closed-loop runs for ``bench simulate --controller NAME`` (lockstep, seeded).

Any controller of :mod:`tools.controllers` runs the same way: a campaign first if it asks for
one (phase ``waiting``), then a lockstep road test from rest, and the passive run on the same
road and seed. For the built-in LQG (an identified model):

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

from bridge.codec import Codec
from controller.api import Controller, as_command
from controller.design import (
    Lqg,
    adaptive_lqg,
    blackbox_design_model,
    design_lqg,
    physical_design_model,
)
from controller.lookahead import sample_from_frame
from controller.session import ControllerSession, SessionConfig
from sim.lookahead import LookaheadConfig, LookaheadSensor
from sim.metrics import trace_metrics
from sim.plant import Plant, PlantTrace
from sim.roads import Road
from sim.vehicle import VehicleParams
from tools.controllers import OfflineSetup, make_controller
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
    """The same design on the true model with the same sensor calibration: the road-adaptive
    default's two weight sets as the identified model's search found them (the oracle measures
    the identification, not the search), any other design's procedure as it is."""
    cfg = session.config
    assert session.calibration is not None
    dt = 1.0 / cfg.rate_hz
    if cfg.method == "black-box":
        true = physical_design_model(plant.params, dt)
        model = blackbox_design_model(true.A, np.hstack([true.Bq, true.Bf]), true.C,
                                      np.hstack([true.Dq, true.Df]), dt, cfg.nominal.wheelbase)
    else:
        model = physical_design_model(plant.params, dt)
    report = session.report
    if report is not None and report.rough_weights is not None:  # the same two weight sets
        step = None if cfg.force_rate_limit is None else cfg.force_rate_limit * dt
        lqg, _ = adaptive_lqg(model, session.calibration.variance, report.weights,
                              report.rough_weights, cfg.force_limit, step)
        return lqg
    lqg, _ = design_lqg(model, session.calibration.variance, method=cfg.method,
                        weights=cfg.weights, force_limit=cfg.force_limit, nominal=cfg.nominal,
                        preview_speed=cfg.preview_speed, force_rate_limit=cfg.force_rate_limit)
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


def controlled_road_test(ctrl: Controller, plant: Plant, road: Road,
                         lookahead: LookaheadConfig | None = None, seed: int = 0) -> PlantTrace:
    """Lockstep closed loop of any controller over ``road`` from rest: the controller answers
    sample ``k`` with the forces for tick ``k+1``; returns the plant's trace.

    A controller with ``on_lookahead`` gets the look-ahead sensor's sample of tick ``k`` after
    it answered sample ``k`` (as the ``LOOKAHEAD`` frame comes after the IMU frames on a bus),
    through an encoded and decoded ``LOOKAHEAD`` frame (E2E included), as on a bus."""
    plant.reset()
    ctrl.new_sequence("road_test")
    feed = getattr(ctrl, "on_lookahead", None)
    sensor = (LookaheadSensor(lookahead or LookaheadConfig(), road, seed)
              if callable(feed) else None)
    tx, rx = Codec(node="PLANT"), Codec(node="CONTROLLER")
    forces = np.zeros(4)
    for k in range(road.v.shape[0]):
        y = plant.tick(road.v[k], forces)
        forces = as_command(ctrl.on_sample(k, y)).forces
        if sensor is not None:
            for name, signals in sensor.frames(k):
                d = rx.decode(tx.encode(name, signals, clip=True))
                if d.valid:
                    feed(k, sample_from_frame(d.signals))  # type: ignore[misc]
    return plant.trace()


def controller_campaign(ctrl: Controller, plant: Plant, max_s: float = 600.0) -> int:
    """The campaign of a controller that asks for one (phase ``waiting``); returns its ticks.

    A controller with a known open-loop plan (the built-in LQG's session) runs as one batch
    (:func:`run_campaign`); any other in lockstep, its posts driving the plant's road input,
    until it reaches ``closed_loop`` (RuntimeError on ``fault`` or after ``max_s`` of plant
    time).
    """
    ctrl.new_sequence("campaign")
    session = getattr(ctrl, "session", None)
    if isinstance(session, ControllerSession):
        return run_campaign(session, plant)
    plant.reset()
    cmd = as_command(np.zeros(4))
    for k in range(int(max_s * plant.rate_hz)):
        y = plant.tick(cmd.post_vel if cmd.posts else np.zeros(4), cmd.forces)
        cmd = as_command(ctrl.on_sample(k, y))
        phase = getattr(ctrl, "phase", "closed_loop")
        if phase == "closed_loop":
            return int(getattr(ctrl, "campaign_ticks", k + 1))
        if phase == "fault":
            break
    raise RuntimeError(f"controller ended its campaign in phase {getattr(ctrl, 'phase', '?')!r}: "
                       f"{getattr(ctrl, 'error', '')}")


def run_controlled(vehicle: VehicleParams, road: Road, controller: str = "lqg", *,
                   rate_hz: float = 500.0, seed: int = 0, imu_noise: str | None = None,
                   cg_shift: float = 0.0, method: str = "grey-box", force_limit: float = 5000.0,
                   campaign_periods: int | None = None,
                   options: dict[str, str] | None = None,
                   lookahead: LookaheadConfig | None = None) -> dict[str, Any]:
    """The whole offline pipeline for one controller on one road; returns the JSON fields.

    Parameters
    ----------
    vehicle : VehicleParams
        The vehicle file (nominal; the plant applies the CG shift to make the truth).
    road : Road
    controller : str
        A name or ``PKG.MODULE:NAME`` of :mod:`tools.controllers`.
    rate_hz : float
        Loop rate, Hz.
    seed : int
        Seed of the IMU noise and of the controller's campaign.
    imu_noise : str or None
        IMU noise profile (None: the vehicle file's).
    cg_shift : float
        The true CG's shift (fraction of a and w).
    method : str
        Identification method (``grey-box``, ``black-box``).
    force_limit : float
        Actuator saturation, N.
    campaign_periods : int or None
        Multisine periods of a campaign (None: the plan's default).
    options : dict or None
        ``ControllerSetup.options`` for a user's controller (``--controller-option``).
    lookahead : LookaheadConfig or None
        The look-ahead sensor for a controller that takes it (None: the sensor's defaults).

    Returns
    -------
    dict
        ``controller``, ``metrics`` (active), ``passive_metrics``, ``wall_time_s``; for a
        controller that identified a model (the built-in LQG) also ``oracle_metrics`` (the same
        design on the true model), ``identification`` and ``design``.
    """
    t0 = time.perf_counter()
    rate = float(rate_hz)
    plant = Plant(vehicle, rate_hz=rate, imu_noise=imu_noise, seed=seed, cg_shift=cg_shift)
    setup = OfflineSetup(rate_hz=rate, nominal=vehicle.params, force_limit=float(force_limit),
                         seed=int(seed), method=method or "grey-box",
                         campaign_periods=None if campaign_periods is None
                         else int(campaign_periods), speed_mps=road.speed_mps, offline=True,
                         options=dict(options or {}), plant=plant, road=road)
    ctrl = make_controller(controller, setup)
    campaign_ticks = (controller_campaign(ctrl, plant)
                      if getattr(ctrl, "phase", "closed_loop") == "waiting" else 0)
    t_ident = time.perf_counter()
    passive = Plant(vehicle, rate_hz=rate, imu_noise=imu_noise, seed=seed, cg_shift=cg_shift)
    passive_trace = passive.run(road.v)
    session = getattr(ctrl, "session", None)
    out: dict[str, Any] = {"controller": controller}
    uses_lookahead = callable(getattr(ctrl, "on_lookahead", None))
    if uses_lookahead or not (isinstance(session, ControllerSession)
                              and session.identified is not None):
        active_trace = controlled_road_test(ctrl, plant, road, lookahead, seed)
        out["metrics"] = trace_metrics(active_trace, plant.params, rate)
        out["passive_metrics"] = trace_metrics(passive_trace, plant.params, rate)
        out["limits"] = limits_summary(active_trace, plant.params, out["metrics"],
                                       out["passive_metrics"], road.name)
        if campaign_ticks:
            out["campaign_s"] = campaign_ticks / rate
    else:
        out.update(_identified_results(session, plant, road, passive_trace, campaign_ticks))
    out["wall_time_s"] = {"campaign_and_identification": t_ident - t0,
                          "total": time.perf_counter() - t0}
    return out


def _identified_results(session: ControllerSession, plant: Plant, road: Road,
                        passive_trace: PlantTrace, campaign_ticks: int) -> dict[str, Any]:
    """Active, passive and oracle metrics, identification and design of an identified LQG."""
    rate = session.config.rate_hz
    active, est = road_test(session, plant, road)
    oracle_session = ControllerSession(session.config, session.plan)
    oracle_session.calibration = session.calibration
    oracle_session.engage(oracle_lqg(plant, session))
    oracle, _ = road_test(oracle_session, plant, road)
    ident = session.identified
    assert ident is not None and session.calibration is not None
    identification: dict[str, Any] = {
        "method": session.config.method,
        "fit_percent": _validation_fit(session, passive_trace),
        "order": ident.order,
        "hankel_singular_values": [float(v) for v in ident.hankel_singular_values],
        "campaign_s": campaign_ticks / rate,
        "noise_variance": [float(v) for v in session.calibration.variance],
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
        "metrics": metrics,
        "passive_metrics": passive_metrics,
        "limits": limits_summary(active, plant.params, metrics, passive_metrics, road.name),
        "oracle_metrics": trace_metrics(oracle, plant.params, rate),
        "identification": identification,
        "design": None if report is None else {
            "deflection_weight": report.weights.mu, "force_weight": report.weights.force,
            "design_peak_mu": report.peak_mu, "design_peak_force_n": report.peak_force_n,
            "road_adaptive_levels": (None if report.roughness_levels is None
                                     else list(report.roughness_levels)),
        },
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
