"""What the identification figures need (Fig. 4-8, 11), taken from an identified session.

The estimated FRFs and the noise calibration are the session's own; the true model's FRF and
poles come from the plant (known in simulation only, for reference). For the black-box route
the full (unreduced) common-pole model is refitted at the order the session's fit chose, since
:func:`controller.identify.identify` keeps only the reduced one. Only glue is written here.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.design import physical_design_model
from controller.session import IMU_OUTPUTS, ControllerSession
from fullcar import StateSpace, linear_imu_model
from sim.plant import Plant, PlantTrace
from tools.offline import nrmse_percent

FloatArray = NDArray[np.float64]


def _design_ss(m: Any) -> StateSpace:
    return StateSpace(m.A, np.hstack([m.Bq, m.Bf]), m.C, np.hstack([m.Dq, m.Df]), m.dt)


def _excitation(session: ControllerSession, plant: Plant) -> dict[str, Any]:
    """One period of the campaign's inputs and IMU outputs, their spectra, the noise floor."""
    plan = session.plan
    U = plan.inputs()
    trace = plant.run(U[:, :4], U[:, 4:])  # the plant's own seeded noise, as in the campaign
    y = trace.imu[:, list(IMU_OUTPUTS)]
    n = plan.period_samples
    start = plan.calibration_samples + plan.lead_in_samples
    seg_u, seg_y = U[start:start + n], y[start:start + n] - y[start:start + n].mean(axis=0)
    cal = y[:plan.calibration_samples]
    cal = cal - cal.mean(axis=0)
    freqs = np.fft.rfftfreq(n, plan.dt)
    spec_u = np.abs(np.fft.rfft(seg_u, axis=0)) * 2.0 / n
    spec_y = np.abs(np.fft.rfft(seg_y, axis=0)) * 2.0 / n
    m = min(cal.shape[0], n)
    spec_noise = np.abs(np.fft.rfft(cal[:m], n=n, axis=0)) * 2.0 / m
    step = 2
    return {"t": np.arange(n)[::step] * plan.dt, "u": seg_u[::step], "y": seg_y[::step],
            "freqs": freqs, "spec_u": spec_u, "spec_y": spec_y, "spec_noise": spec_noise,
            "band_hz": plan.band_hz}


def identification_artefacts(session: ControllerSession, plant: Plant, passive: PlantTrace,
                             truth: FloatArray) -> dict[str, Any]:
    """FRFs (estimated, identified, full fit, true), poles, Hankel values, validation, excitation.

    Parameters
    ----------
    session : ControllerSession
        Identified and designed.
    plant : Plant
        The true plant (for the reference FRF and poles).
    passive : PlantTrace
        A passive bumpy-road run of the true plant (open-loop validation, Fig. 11).
    truth : ndarray, shape (N, 3)
        Its noise-free outputs ``[az, q, p]``.
    """
    ident, frf = session.identified, session.frf
    assert ident is not None and frf is not None
    dt = 1.0 / plant.rate_hz
    freqs = np.asarray(frf.freqs_hz, dtype=float)
    true_ss = linear_imu_model(plant.params, dt, rates=frf.outputs != "accelerations")
    ident_ss = _design_ss(ident.model)
    band = np.asarray(freqs[np.any(frf.excited(), axis=1)])
    dense = np.geomspace(band.min(), band.max(), 200)
    out: dict[str, Any] = {
        "method": ident.method, "freqs": freqs, "H": frf.H, "coherence": frf.coherence,
        "freqs_dense": dense, "H_identified": ident_ss.frf(dense), "H_true": true_ss.frf(dense),
        "hsv": np.asarray(ident.hankel_singular_values, dtype=float), "order": ident.order,
        "poles_identified": np.linalg.eigvals(ident.model.A),
        "poles_true": np.linalg.eigvals(physical_design_model(plant.params, dt).A),
        "excitation": _excitation(session, plant),
    }
    report = ident.fit_report
    if report is not None:
        blackbox = importlib.import_module("controller.blackbox")
        full, _ = blackbox.fit_common_poles(frf, order=int(report.order))
        out["H_full"] = full.frf(dense)
        out["poles_full"] = np.asarray(report.poles_z)
        out["full_states"] = int(full.n_states)
    u = np.hstack([passive.q, np.zeros_like(passive.q)])
    x = np.zeros(ident_ss.n_states)
    yhat = np.empty((u.shape[0], 3))
    for k in range(u.shape[0]):
        yhat[k] = ident_ss.C @ x + ident_ss.D @ u[k]
        x = ident_ss.A @ x + ident_ss.B @ u[k]
    out["validation"] = {"t": passive.t, "truth": truth, "identified": yhat,
                         "fit_percent": nrmse_percent(truth, yhat)}
    return out
