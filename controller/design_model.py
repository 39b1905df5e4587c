"""The discrete design model of the LQG: the physical (grey-box) or the identified (black-box) one.

Re-exported by :mod:`controller.design`. Only glue is written here; the physics is
:mod:`fullcar`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fullcar import (
    FullCarParams,
    body_acceleration_output,
    continuous_model,
    discretize_zoh,
    imu_output,
    warp_free,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DesignModel:
    """A discrete model for the LQG design.

    Attributes
    ----------
    A, Bq, Bf : ndarray
        ``x+ = A x + Bq q + Bf F``; shapes (n, n), (n, 4), (n, 4).
    C, Dq, Df : ndarray
        IMU outputs ``y = C x + Dq q + Df F``, shapes (3, n), (3, 4), (3, 4).
    Cz, Dz : ndarray
        Performance outputs ``z = Cz x + Dz F``, shapes (r, n), (r, 4).
    z_names : tuple of str
        Names of the performance outputs.
    dt : float
        Sample time, s.
    wheelbase : float
        a + b, m (for the design road and the preview).
    full : DesignModel or None
        A physical model's 15-state twin, warp mode included
        (:func:`physical_design_model`); None for any other model.
    """

    A: FloatArray
    Bq: FloatArray
    Bf: FloatArray
    C: FloatArray
    Dq: FloatArray
    Df: FloatArray
    Cz: FloatArray
    Dz: FloatArray
    z_names: tuple[str, ...]
    dt: float
    wheelbase: float
    full: DesignModel | None = None

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def index(self, prefix: str) -> list[int]:
        """Indices of the performance outputs whose name starts with ``prefix``."""
        return [i for i, n in enumerate(self.z_names) if n.startswith(prefix)]


def physical_design_model(p: FullCarParams, dt: float, rates: bool = True,
                          warp: bool = False) -> DesignModel:
    """The 14-state warp-free ZOH model of ``p`` with physical performance outputs.

    Its :attr:`DesignModel.full` is the same car on all 15 states (``warp=True``): the road's
    warp (the static mode no force or body motion reaches) still loads the tyres, which the
    weight search must count (:mod:`controller.minimax`); no LQR can be designed on it.
    """
    A, B = continuous_model(p)
    C, D = imu_output(p, rates=rates)
    Cb, Db = body_acceleration_output(p)
    if warp:
        Az, Bz, V = A, B, np.eye(A.shape[0])
    else:
        Az, Bz, V = warp_free(A, B, p)
    Ad, Bd = discretize_zoh(Az, Bz, dt)
    loads = np.array(p.static_wheel_loads())
    C15 = np.zeros((11, 15))
    D15 = np.zeros((11, 8))
    C15[0:3] = Cb
    D15[0:3] = Db
    for i in range(4):
        C15[3 + i, 4 + i] = p.kt / loads[i]
        C15[7 + i, i] = 1.0 / p.zmax
    names = ("zdd", "thdd", "phdd", "eta1", "eta2", "eta3", "eta4", "mu1", "mu2", "mu3", "mu4")
    return DesignModel(
        A=Ad, Bq=Bd[:, :4], Bf=Bd[:, 4:], C=C @ V, Dq=D[:, :4], Df=D[:, 4:],
        Cz=C15 @ V, Dz=D15[:, 4:], z_names=names, dt=dt, wheelbase=p.wheelbase,
        full=None if warp else physical_design_model(p, dt, rates, warp=True),
    )


def blackbox_design_model(A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray,
                          dt: float, wheelbase: float, rates: bool = True) -> DesignModel:
    """A design model from a discrete identified model (inputs [q1..q4, F1..F4]).

    With rate outputs the pitch and roll accelerations are their forward differences
    ``(C_i (A - I) x + C_i B u) / dt``; with acceleration outputs they are used as they are.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    if B.shape[1] != 8 or C.shape[0] != 3:
        raise ValueError(f"identified model B {B.shape}, C {C.shape}: expected (n, 8), (3, n)")
    n = A.shape[0]
    Cz = C.copy()
    Dz = D[:, 4:].copy()
    if rates:
        Cz[1:] = C[1:] @ (A - np.eye(n)) / dt
        Dz[1:] = C[1:] @ B[:, 4:] / dt
    return DesignModel(
        A=A, Bq=B[:, :4], Bf=B[:, 4:], C=C, Dq=D[:, :4], Df=D[:, 4:], Cz=Cz, Dz=Dz,
        z_names=("az", "thdd", "phdd"), dt=dt, wheelbase=wheelbase,
    )


def road_state_model(model: DesignModel, corr_s: float) -> DesignModel:
    """``model`` with a first-order (Gauss-Markov) road-velocity state per corner.

    The road vertical velocity at each corner is modelled as ``r+ = alpha r + w`` with
    ``alpha = exp(-dt / corr_s)`` (a stochastic model of roads in general, not of any given
    road). States ``[x (n), r (4)]``: ``x+ = A x + Bq r + Bf F``, ``y = C x + Dq r + Df F``.
    ``Bq`` of the result (n + 4, 4) is where the driving noise ``w`` enters; ``Dq`` is zero
    (the road is a state); ``Cz`` is padded with zeros.

    Parameters
    ----------
    model : DesignModel
        Road inputs as velocities, one per corner (FL FR RL RR).
    corr_s : float
        Correlation time, s (> 0).
    """
    if not corr_s > 0:
        raise ValueError(f"road correlation time={corr_s!r}: expected > 0 s")
    n = model.n_states
    na = n + 4
    A = np.zeros((na, na))
    A[:n, :n] = model.A
    A[:n, n:] = model.Bq
    A[n:, n:] = np.exp(-model.dt / corr_s) * np.eye(4)
    Bw = np.zeros((na, 4))
    Bw[n:] = np.eye(4)
    Bf = np.vstack([model.Bf, np.zeros((4, 4))])
    C = np.hstack([model.C, model.Dq])
    Cz = np.hstack([model.Cz, np.zeros((model.Cz.shape[0], 4))])
    return DesignModel(A=A, Bq=Bw, Bf=Bf, C=C, Dq=np.zeros_like(model.Dq), Df=model.Df,
                       Cz=Cz, Dz=model.Dz, z_names=model.z_names, dt=model.dt,
                       wheelbase=model.wheelbase)


def closed_loop(model: DesignModel, q: FloatArray,
                law: Callable[[int, FloatArray], FloatArray]) -> dict[str, FloatArray]:
    """Closed loop of ``model`` over road velocities ``q`` (n, 4) from rest: the forces of
    tick ``k+1`` are ``law(k, x_k+1)``. Returns ``z`` (n, r) performance outputs and ``F``
    (n, 4) forces, N."""
    n = q.shape[0]
    x = np.zeros(model.n_states)
    F = np.zeros(4)
    zs = np.empty((n, model.Cz.shape[0]))
    Fs = np.empty((n, 4))
    for k in range(n):
        zs[k] = model.Cz @ x + model.Dz @ F
        Fs[k] = F
        x = model.A @ x + model.Bq @ q[k] + model.Bf @ F
        F = law(k, x)
    return {"z": zs, "F": Fs}
