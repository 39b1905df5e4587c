"""The report's independent study runs: each a picklable function of a small spec dict.

A spec is a plain ``dict`` with a ``"kind"`` (``pipeline``, ``observer``, ``measurement``) and
its settings; :func:`run_study` dispatches it and returns a ``dict`` of numbers, lists and numpy
arrays (picklable, so any executor can ship it back). Every study is seeded and deterministic:
running the same spec twice gives the same numbers, which is what the report's tests check.

``pipeline`` is the offline lockstep pipeline of ``tools.offline`` (campaign, identification,
design, lockstep road tests, passive run, oracle) with the same building blocks
(:func:`tools.offline.run_campaign`, :func:`tools.offline.road_test`,
:func:`tools.offline.oracle_lqg`) so that one identification serves many roads; on one road it
gives the numbers of :func:`tools.offline.run_controlled`. It adds three knobs the offline runner
does not have (IMU noise scale, extra bus delay; the force limit it has), applied on the plant
side only (the controller never learns them). Only glue is written here.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.calibration import calibrate
from controller.design import design_lqg, physical_design_model
from controller.excitation import multisine_plan
from controller.session import IMU_OUTPUTS, ControllerSession, SessionConfig
from sim.metrics import trace_metrics
from sim.plant import Plant, PlantTrace
from sim.roads import Road
from tools.cmd_simulate import build_road, build_vehicle
from tools.limits import limits_summary
from tools.offline import nrmse_percent, oracle_lqg, road_test, run_campaign, run_controlled
from tools.report.artefacts import identification_artefacts
from tools.report.limits import limits_study
from tools.report.plan import road_key

FloatArray = NDArray[np.float64]
Spec = dict[str, Any]
RATE_HZ = 500.0


def study_id(spec: Spec) -> str:
    """The spec's name (its ``"id"``)."""
    return str(spec["id"])


def run_study(spec: Spec) -> dict[str, Any]:
    """Run one study spec; the result carries the spec back under ``"spec"``."""
    kind = spec.get("kind")
    funcs = {"pipeline": pipeline, "observer": observer, "measurement": measurement,
             "offline": offline_reference, "baseline": baseline, "limits": limits_study}
    if kind not in funcs:
        raise ValueError(f"study kind {kind!r}: expected one of {sorted(funcs)}")
    t0 = time.perf_counter()
    out = funcs[kind](spec)
    out["spec"] = dict(spec)
    out["wall_s"] = time.perf_counter() - t0
    return out


def truth_outputs(trace: PlantTrace) -> FloatArray:
    """Noise-free ``[az at the IMU (gravity removed), pitch rate, roll rate]``, (N, 3)."""
    return np.column_stack([trace.az_imu, trace.imu_truth[:, 4], trace.imu_truth[:, 3]])


def _plant(spec: Spec, cg_shift: float | None = None) -> Plant:
    vehicle = build_vehicle(spec.get("vehicle"), spec.get("imu_noise"))
    plant = Plant(vehicle, rate_hz=RATE_HZ, imu_noise=spec.get("imu_noise"),
                  seed=int(spec.get("seed", 0)),
                  cg_shift=float(spec.get("cg_shift", 0.0) if cg_shift is None else cg_shift))
    plant.imu.sigma = plant.imu.sigma * float(spec.get("noise_scale", 1.0))
    return plant


def _session(spec: Spec, plant: Plant) -> ControllerSession:
    """A session through its campaign on ``plant`` (identified and designed)."""
    extra: dict[str, Any] = {}
    if spec.get("preview_speed") is not None:  # wheelbase preview at this road speed
        extra["preview_speed"] = float(spec["preview_speed"])
    config = SessionConfig(rate_hz=RATE_HZ, method=spec.get("method", "grey-box"),
                           nominal=plant.nominal.params,
                           force_limit=float(spec.get("force_limit", 5000.0)), **extra)
    periods = spec.get("campaign_periods")
    seed = int(spec.get("seed", 0))
    plan = (multisine_plan(RATE_HZ, seed=seed) if periods is None
            else multisine_plan(RATE_HZ, seed=seed, n_periods=int(periods)))
    session = ControllerSession(config, plan)
    run_campaign(session, plant)
    return session


def delayed_road_test(session: ControllerSession, plant: Plant, road: Road,
                      delay: int) -> PlantTrace:
    """Lockstep closed loop with ``delay`` extra ticks between a command and its tick."""
    if delay == 0:
        return road_test(session, plant, road)[0]
    plant.reset()
    session.restart_closed_loop()
    queue: deque[FloatArray] = deque([np.zeros(4)] * (delay + 1))
    for k in range(road.v.shape[0]):
        y = plant.tick(road.v[k], queue.popleft())
        queue.append(session.on_sample(k, y).forces)
    return plant.trace()


def _decimated(trace: PlantTrace, plant: Plant, step: int) -> dict[str, FloatArray]:
    p = plant.params
    static = np.asarray(p.static_wheel_loads(9.81))
    return {"t": trace.t[::step], "az": trace.az_imu[::step],
            "acc": trace.acc_cg[::step, 1:], "mu": trace.susp_defl[::step] / p.zmax,
            "eta": p.kt * trace.tyre_defl[::step] / static, "forces": trace.forces[::step]}


def pipeline(spec: Spec) -> dict[str, Any]:
    """Identify once, then the lockstep road tests, passive runs and oracle on every road.

    Spec keys: ``vehicle`` (name/file, default sedan), ``method``, ``imu_noise``, ``seed``,
    ``campaign_periods``, ``cg_shift``, ``noise_scale`` (x the profile's sigma), ``force_limit``
    (N), ``extra_delay`` (ticks), ``roads`` (list of ``[name, speed, duration, road_seed]``),
    ``oracle`` (bool), ``traces`` (road keys whose time series to keep), ``artefacts`` (bool:
    FRFs, poles, Hankel values, excitation, validation for Fig. 4-8, 11).
    """
    plant = _plant(spec)
    session = _session(spec, plant)
    ident = session.identified
    assert ident is not None and session.calibration is not None
    oracle = oracle_lqg(plant, session) if spec.get("oracle", True) else None
    delay = int(spec.get("extra_delay", 0))
    keep = set(spec.get("traces", []))
    roads: dict[str, Any] = {}
    for r in spec.get("roads", []):
        key = road_key(r)
        road = build_road(r[0], float(r[1]), float(r[2]), plant.nominal, RATE_HZ,
                          int(r[3]) if len(r) > 3 else 0)
        active = delayed_road_test(session, plant, road, delay)
        passive = _plant(spec).run(road.v)
        entry: dict[str, Any] = {
            "road": r[0], "speed_mps": float(r[1]),
            "active": trace_metrics(active, plant.params, RATE_HZ),
            "passive": trace_metrics(passive, plant.params, RATE_HZ),
        }
        entry["limits"] = limits_summary(active, plant.params, entry["active"], entry["passive"],
                                         r[0])
        if oracle is not None:
            osess = ControllerSession(session.config, session.plan)
            osess.calibration = session.calibration
            osess.engage(oracle)
            otrace = delayed_road_test(osess, plant, road, delay)
            entry["oracle"] = trace_metrics(otrace, plant.params, RATE_HZ)
            entry["oracle_limits"] = limits_summary(otrace, plant.params, entry["oracle"],
                                                    entry["passive"], r[0])
        if key in keep:
            entry["trace_active"] = _decimated(active, plant, 2)
            entry["trace_passive"] = _decimated(passive, plant, 2)
        roads[key] = entry
    out: dict[str, Any] = {
        "roads": roads, "order": ident.order,
        "hankel_singular_values": np.asarray(ident.hankel_singular_values, dtype=float),
        "campaign_s": session.campaign_ticks / RATE_HZ,
        "noise_std": np.sqrt(session.calibration.variance),
        "vehicle": plant.nominal.name,
    }
    bumpy = build_road("bumpy", 20.0, 4.3, plant.nominal, RATE_HZ, 0)
    passive = _plant(spec).run(bumpy.v)
    m = ident.model
    out["fit_percent"] = nrmse_percent(truth_outputs(passive), _model_response(m, passive.q))
    if ident.greybox is not None:
        g = ident.greybox
        out["parameters"] = {n: {"estimate": v[0], "stderr": v[1],
                                 "truth": float(getattr(plant.params, n))}
                             for n, v in g.table().items()}
        out["jacobian_condition"] = float(g.jacobian_condition)
    if spec.get("artefacts"):
        out["artefacts"] = identification_artefacts(session, plant, passive,
                                                    truth_outputs(passive))
    return out


def _model_response(m: Any, q: FloatArray) -> FloatArray:
    """Open-loop response of a design model to road velocities ``q`` (N, 4), (N, 3)."""
    x = np.zeros(m.n_states)
    y = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        y[k] = m.C @ x + m.Dq @ q[k]
        x = m.A @ x + m.Bq @ q[k]
    return y


def _time_to(ratio: FloatArray, t: FloatArray, level: float) -> float:
    """First time after which ``ratio`` stays below ``level`` (inf if never)."""
    above = np.flatnonzero(ratio >= level)
    if above.size == 0:
        return float(t[0])
    if above[-1] + 1 >= t.size:
        return float("inf")
    return float(t[above[-1] + 1])


def _run_observer(session: ControllerSession, trace: PlantTrace, x0: FloatArray | None
                  ) -> tuple[FloatArray, FloatArray]:
    """The session's Kalman filter over a passive trace: (states, output estimates)."""
    assert session.lqg is not None and session.calibration is not None
    kf, bias = session.lqg.kf, session.calibration.bias
    y = trace.imu[:, list(IMU_OUTPUTS)] - bias
    x = np.zeros(kf.n_states) if x0 is None else x0.copy()
    xs = np.empty((y.shape[0], kf.n_states))
    ys = np.empty((y.shape[0], 3))
    F = np.zeros(4)
    for k in range(y.shape[0]):
        post = kf.update(x, y[k], F)
        xs[k], ys[k] = post, kf.output(post, F)
        x = kf.predict(post, F)
    return xs, ys


def observer(spec: Spec) -> dict[str, Any]:
    """Fig. 12 (convergence from a wrong initial state) and Fig. 13 (CG shifts), passive car.

    The observer is the grey-box LQG's Kalman filter, identified once on the nominal car; the
    true car then carries each CG shift of ``spec["shifts"]`` (fractions) on the bumpy road.
    """
    plant = _plant(spec, cg_shift=0.0)
    session = _session(spec, plant)
    assert session.lqg is not None
    road = build_road("bumpy", 20.0, float(spec.get("duration", 10.0)), plant.nominal, RATE_HZ, 0)
    trace = _plant(spec, cg_shift=0.0).run(road.v)
    truth = truth_outputs(trace)
    kf = session.lqg.kf
    rng = np.random.default_rng(int(spec.get("seed", 0)))
    x0 = rng.standard_normal(kf.n_states)
    x0 *= np.max(np.abs(truth), axis=0)[0] / max(float(np.abs(kf.C[0] @ x0)), 1e-12)
    xs_ok, ys_ok = _run_observer(session, trace, None)
    xs_bad, ys_bad = _run_observer(session, trace, x0)
    ratio = np.linalg.norm(xs_bad - xs_ok, axis=1) / np.linalg.norm(x0)
    out_ratio = np.max(np.abs(ys_bad - ys_ok) / np.max(np.abs(truth), axis=0), axis=1)
    poles = kf.error_poles()
    out: dict[str, Any] = {
        "t": trace.t, "truth": truth, "estimate_wrong_start": ys_bad, "estimate": ys_ok,
        "initial_error_ratio": ratio, "time_to_5pct_s": _time_to(ratio, trace.t, 0.05),
        "output_error_ratio": out_ratio,
        "output_time_to_5pct_s": _time_to(out_ratio, trace.t, 0.05),
        "slowest_error_time_constant_s":
            float(-1.0 / (RATE_HZ * np.log(np.max(np.abs(poles))))),
        "shifts": {},
    }
    for f in spec.get("shifts", [0.0, 0.05, 0.1, 0.15, 0.2]):
        tr = _plant(spec, cg_shift=float(f)).run(road.v)
        y_true = truth_outputs(tr)
        _, yhat = _run_observer(session, tr, None)
        err = y_true - yhat
        out["shifts"][f"{float(f):g}"] = {
            "shift": float(f), "error": err[::2],
            "accuracy_percent": nrmse_percent(y_true, yhat),
            "error_rms": np.sqrt(np.mean(err**2, axis=0)),
        }
    return out


def measurement(spec: Spec) -> dict[str, Any]:
    """The IMU noise profile and the measured rates vs differentiated gyro, true-model LQG.

    The design model is the true car (the oracle), with outputs ``[az, q, p]`` (rates as
    measured) or ``[az, theta'', phi'']`` (``differentiate``: backward difference of the gyro, as
    the paper does); the noise variance comes from a calibration of 1000 samples at rest.
    """
    plant = _plant(spec)
    diff = bool(spec.get("differentiate", False))
    dt = 1.0 / RATE_HZ
    rest = plant.run(np.zeros((1000, 4))).imu[:, list(IMU_OUTPUTS)]
    if diff:
        rest = np.column_stack([rest[1:, 0], np.diff(rest[:, 1:], axis=0) / dt])
    cal = calibrate(rest)
    model = physical_design_model(plant.params, dt, rates=not diff)
    lqg, report = design_lqg(model, cal.variance, method="grey-box")
    road = build_road("bumpy", 20.0, 4.3, plant.nominal, RATE_HZ, 0)
    plant.reset()
    lqg.reset()
    F = np.zeros(4)
    prev: FloatArray | None = None
    for k in range(road.v.shape[0]):
        y = plant.tick(road.v[k], F)[list(IMU_OUTPUTS)]
        meas = y.copy()
        if diff:
            meas[1:] = 0.0 if prev is None else (y[1:] - prev) / dt
            prev = y[1:].copy()
        F = lqg.on_measurement(meas - cal.bias, F)
    active = plant.trace()
    passive = _plant(spec).run(road.v)
    return {"active": trace_metrics(active, plant.params, RATE_HZ),
            "passive": trace_metrics(passive, plant.params, RATE_HZ),
            "noise_std": np.sqrt(cal.variance), "design_peak_mu": report.peak_mu}


def baseline(spec: Spec) -> dict[str, Any]:
    """A controller of :mod:`tools.controllers` (``spec["controller"]``, e.g. the skyhook of
    ``examples/``) on each road, beside the passive run: ``{"roads": {key: {passive, active}}}``.
    """
    vehicle = build_vehicle(spec.get("vehicle"), spec.get("imu_noise"))
    roads: dict[str, Any] = {}
    for r in spec["roads"]:
        road = build_road(r[0], float(r[1]), float(r[2]), vehicle, RATE_HZ, int(r[3]))
        out = run_controlled(vehicle, road, spec["controller"], rate_hz=RATE_HZ,
                             seed=int(spec.get("seed", 0)), imu_noise=spec.get("imu_noise"),
                             campaign_periods=spec.get("campaign_periods"))
        roads[road_key(r)] = {"passive": out["passive_metrics"], "active": out["metrics"],
                              "limits": out["limits"]}
    return {"roads": roads}


def offline_reference(spec: Spec) -> dict[str, Any]:
    """:func:`tools.offline.run_controlled` on one road (what ``bench simulate`` prints)."""
    vehicle = build_vehicle(spec.get("vehicle"), spec.get("imu_noise"))
    r = spec["road"]
    road = build_road(r[0], float(r[1]), float(r[2]), vehicle, RATE_HZ, int(spec.get("seed", 0)))
    return dict(run_controlled(vehicle, road, "lqg", rate_hz=RATE_HZ,
                               seed=int(spec.get("seed", 0)),
                               method=spec.get("method", "grey-box"),
                               imu_noise=spec.get("imu_noise"),
                               campaign_periods=spec.get("campaign_periods")))
