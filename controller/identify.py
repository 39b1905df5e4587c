"""From measured FRFs to a design model: the grey-box or the black-box route.

Grey-box: :func:`controller.greybox.fit_greybox` gives physical parameters, and the design model
is the fitted full car (:func:`controller.design.physical_design_model`, 14 warp-free states).
Black-box (the paper's baseline): ``controller.blackbox.fit_common_poles`` then
``controller.reduction.balanced_truncation``, and the design model is the reduced identified
model (:func:`controller.design.blackbox_design_model`). Hankel singular values are reported for
both (for the grey-box route: of its 14-state model, from python-control's ``hsvd``).

Only glue is written here.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from controller.design import DesignModel, blackbox_design_model, physical_design_model
from controller.greybox import FIT_NAMES, GreyBoxResult, fit_greybox
from fullcar import FullCarParams

if TYPE_CHECKING:
    import control

FloatArray = NDArray[np.float64]
#: States kept by the black-box route's balanced truncation (the paper's 14, the minimal order of
#: the full car from [q, F] to the IMU).
BLACKBOX_ORDER = 14


@dataclass(frozen=True)
class IdentifiedModel:
    """The outcome of identification.

    Attributes
    ----------
    model : DesignModel
    method : str
    hankel_singular_values : ndarray
    greybox : GreyBoxResult or None
    fit_report : object or None
        The black-box fit's report.
    """

    model: DesignModel
    method: str
    hankel_singular_values: FloatArray
    greybox: GreyBoxResult | None = None
    fit_report: Any = None

    @property
    def order(self) -> int:
        return self.model.n_states

    def imu_state_space(self) -> control.StateSpace:
        """The identified model from ``[q, F]`` to the IMU outputs (python-control, discrete)."""
        import control  # not at the top: it imports matplotlib.pyplot (~1 s)

        m = self.model
        return control.ss(m.A, np.hstack([m.Bq, m.Bf]), m.C, np.hstack([m.Dq, m.Df]), m.dt)

    def arrays(self) -> dict[str, Any]:
        """Arrays for an npz file (``model_*``, ``hsv``, ``param_*``)."""
        m = self.model
        out: dict[str, Any] = {
            "model_A": m.A, "model_Bq": m.Bq, "model_Bf": m.Bf, "model_C": m.C,
            "model_Dq": m.Dq, "model_Df": m.Df, "model_Cz": m.Cz, "model_Dz": m.Dz,
            "model_z_names": np.array(m.z_names), "hsv": self.hankel_singular_values,
        }
        if self.greybox is not None:
            g = self.greybox
            out["param_names"] = np.array(FIT_NAMES)
            out["param_values"] = np.array([getattr(g.params, n) for n in FIT_NAMES])
            out["param_stderr"] = np.array([g.stderr[n] for n in FIT_NAMES])
            out["fit_cost"] = g.cost
            out["fit_jacobian_condition"] = g.jacobian_condition
        if self.fit_report is not None:
            for key, value in vars(self.fit_report).items():
                arr = np.asarray(value)
                if arr.dtype.kind in "biufc":
                    out[f"fit_{key}"] = arr
        return out


def _hsv(model: DesignModel) -> FloatArray:
    """Hankel singular values of the discrete model (scipy's discrete Lyapunov solver)."""
    B = np.hstack([model.Bq, model.Bf])
    Wc = scipy.linalg.solve_discrete_lyapunov(model.A, B @ B.T)
    Wo = scipy.linalg.solve_discrete_lyapunov(model.A.T, model.C.T @ model.C)
    ev = np.linalg.eigvals(Wc @ Wo)
    return np.sort(np.sqrt(np.abs(ev.real)))[::-1]


def identify(frf: Any, method: str, nominal: FullCarParams, rate_hz: float) -> IdentifiedModel:
    """Identify a design model from an :class:`~controller.frf.FrfEstimate`.

    Parameters
    ----------
    frf : FrfEstimate
    method : {"grey-box", "black-box"}
    nominal : FullCarParams
        Grey-box starting guess; black-box: only its wheelbase (design road) is used.
    rate_hz : float
    """
    dt = 1.0 / rate_hz
    rates = getattr(frf, "outputs", "rates") != "accelerations"
    if method == "grey-box":
        result = fit_greybox(frf, nominal, rate_hz)
        model = physical_design_model(result.params, dt, rates=rates)
        return IdentifiedModel(model, method, _hsv(model), greybox=result)
    if method == "black-box":
        blackbox = importlib.import_module("controller.blackbox")
        reduction = importlib.import_module("controller.reduction")
        full, report = blackbox.fit_common_poles(frf)
        reduced, hsv = reduction.balanced_truncation(full, order=BLACKBOX_ORDER)
        model = blackbox_design_model(reduced.A, reduced.B, reduced.C, reduced.D, dt,
                                      nominal.wheelbase, rates=rates)
        return IdentifiedModel(model, method, np.asarray(hsv, dtype=float), fit_report=report)
    raise ValueError(f"method={method!r}: expected 'grey-box' or 'black-box'")
