"""LQG assembly: design model, weights, the peak_mu-guaranteeing weight search, the runtime LQG.

Two routes (``method``):

* ``grey-box`` (default): the design model is the fitted physical full car in its 14 warp-free
  coordinates. The LQR cost weights the body accelerations at the CG (through the output
  equation, with the force feed-through cross term), the relative tyre loads ``eta_i``, the
  relative suspension deflections ``mu_i = x_i / zmax`` and the forces. The deflection weight is
  raised (doubling, then bisection in log scale) until the bumpy road of the paper (h = 0.1 m,
  lambda = 20 m, 20 m/s, right track 1.0 m behind the left, rear tau = (a + b) / V behind the
  front), simulated on the design model itself in closed loop with the LQG and the actuator
  clipping, gives ``peak_mu <= 0.9``.
* ``black-box`` (the paper's baseline): the states of an identified model are not physical, so
  only the IMU outputs can be weighted: vertical acceleration at the IMU and the pitch and roll
  accelerations (forward difference of the identified rate outputs), plus a fixed force weight
  (:data:`BLACKBOX_FORCE_WEIGHT`, chosen so that the sedan's bumpy-road peak_mu is about 0.85; no
  deflection is computable, so no search).

The observer is :mod:`controller.kalman` (road velocity as process noise, IMU noise from the
calibration). Written by hand: the glue, the weights and the search; Riccati solutions are
python-control's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from controller.kalman import SteadyStateKalman, design_kalman
from controller.lqr import LqrGain, dlqr_gain, output_cost
from fullcar import (
    FullCarParams,
    body_acceleration_output,
    continuous_model,
    discretize_zoh,
    imu_output,
    warp_free,
)

FloatArray = NDArray[np.float64]

#: Force weight of the black-box route, per (kN)^2 (cost otherwise in (m/s^2)^2, (rad/s^2)^2).
BLACKBOX_FORCE_WEIGHT = 0.1
#: Road-velocity standard deviation per sample the observer assumes, m/s (see docs/control.md).
ROAD_VELOCITY_STD = 0.3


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

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def index(self, prefix: str) -> list[int]:
        """Indices of the performance outputs whose name starts with ``prefix``."""
        return [i for i, n in enumerate(self.z_names) if n.startswith(prefix)]


@dataclass(frozen=True)
class DesignWeights:
    """LQR weights (cost per unit of each normalised performance output squared).

    Attributes
    ----------
    acc : (float, float, float)
        Heave (m/s^2), pitch and roll (rad/s^2) acceleration weights.
    eta : float
        Relative tyre-load weight (each wheel).
    mu : float
        Relative deflection weight (each corner); the search's starting value.
    force : float
        Force weight per (kN)^2.
    target_peak_mu : float
        The search raises ``mu`` until the design bumpy road's peak_mu is at most this.
    road_std : float
        Road velocity std per sample assumed by the observer, m/s.
    state_noise : float
        Relative extra process noise on every state (robustness).
    """

    acc: tuple[float, float, float] = (1.0, 1.0, 4.0)
    eta: float = 2.0
    mu: float = 0.05
    force: float = 1e-2
    target_peak_mu: float = 0.9
    road_std: float = ROAD_VELOCITY_STD
    state_noise: float = 0.0


@dataclass(frozen=True)
class DesignReport:
    """What the design did: the final weights and the design-model bumpy response."""

    weights: DesignWeights
    peak_mu: float
    peak_force_n: float
    rms: dict[str, float]
    iterations: int
    spectral_radius: float


@dataclass
class Lqg:
    """The runtime LQG: Kalman filter + LQR gain + clipping, in the one-sample-delay timeline.

    Call :meth:`on_measurement` with each sample ``y_k`` (bias removed, (3,)) and the force
    ``F_k`` that acted at tick k; it returns the clipped ``F_k+1``. :meth:`on_missing` advances
    the estimator by a tick without a measurement.
    """

    kf: SteadyStateKalman
    K: FloatArray
    force_limit: float
    x_prior: FloatArray = field(init=False)
    x_post: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self, x0: FloatArray | None = None) -> None:
        n = self.kf.n_states
        self.x_prior = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).copy()
        self.x_post = self.x_prior.copy()

    def on_measurement(self, y: FloatArray, F: FloatArray) -> FloatArray:
        """Update with ``y_k``, predict with ``F_k``; return ``F_k+1 = clip(-K x_k+1|k)``."""
        self.x_post = self.kf.update(self.x_prior, y, F)
        self.x_prior = self.kf.predict(self.x_post, F)
        return self.command()

    def on_missing(self, F: FloatArray) -> None:
        """No sample at tick k: time update only, ``x_k+1|k = A x_k|k-1 + Bf F_k``."""
        self.x_post = self.x_prior
        self.x_prior = self.kf.predict(self.x_prior, F)

    def command(self) -> FloatArray:
        """The clipped force for the predicted state, N (4,)."""
        return np.clip(-self.K @ self.x_prior, -self.force_limit, self.force_limit)

    def output_estimate(self, F: FloatArray) -> FloatArray:
        """Filtered IMU output estimate ``C x_k|k + Df F_k`` (3,)."""
        return self.kf.output(self.x_post, F)


def physical_design_model(p: FullCarParams, dt: float, rates: bool = True) -> DesignModel:
    """The 14-state warp-free ZOH model of ``p`` with physical performance outputs."""
    A, B = continuous_model(p)
    C, D = imu_output(p, rates=rates)
    Cb, Db = body_acceleration_output(p)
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


def bumpy_road(rate_hz: float, wheelbase: float, speed: float = 20.0, duration: float = 5.0,
               height: float = 0.1, wavelength: float = 20.0,
               right_lag_m: float = 1.0) -> FloatArray:
    """The paper's bumpy road (eq. (29)) as ZOH road velocities, m/s, shape (n, 4).

    Two cosine bumps of ``height`` over ``2 wavelength``; FR and RR meet it ``right_lag_m`` after
    FL and RL, the rear ``wheelbase`` after the front. Velocity ``(z[k+1] - z[k]) dt^-1``.
    """
    dt = 1.0 / rate_hz
    n = round(duration * rate_hz)
    t = np.arange(n + 1) * dt
    delays = np.array([0.0, right_lag_m, wheelbase, wheelbase + right_lag_m]) / speed
    omega = 2.0 * np.pi * speed / wavelength
    z = np.zeros((n + 1, 4))
    for i, d in enumerate(delays):
        s = t - d
        on = (s >= 0) & (s <= 2.0 * wavelength / speed)
        z[on, i] = 0.5 * height * (1.0 - np.cos(omega * s[on]))
    return np.diff(z, axis=0) / dt


def build_lqg(model: DesignModel, noise_var: FloatArray, W: FloatArray, Rf: FloatArray,
              road_std: float, force_limit: float, state_noise: float = 0.0
              ) -> tuple[Lqg, LqrGain]:
    """The LQG for output weights ``W`` (r,) and force weights ``Rf`` (4,) on ``model``."""
    Q, R, N = output_cost(model.Cz, model.Dz, W, Rf)
    gain = dlqr_gain(model.A, model.Bf, Q, R, N)
    kf = design_kalman(model.A, model.Bf, model.Bq, model.C, model.Df,
                       road_std**2 * np.eye(4), np.asarray(noise_var, dtype=float),
                       state_noise=state_noise)
    return Lqg(kf=kf, K=gain.K, force_limit=force_limit), gain


def simulate_design(model: DesignModel, lqg: Lqg, q: FloatArray) -> dict[str, FloatArray]:
    """Closed loop of ``lqg`` on ``model`` over road velocities ``q`` (n, 4), noise-free.

    Returns ``{"z": (n, r) performance outputs, "F": (n, 4) forces}``.
    """
    n = q.shape[0]
    x = np.zeros(model.n_states)
    F = np.zeros(4)
    lqg.reset()
    zs = np.empty((n, model.Cz.shape[0]))
    Fs = np.empty((n, 4))
    for k in range(n):
        y = model.C @ x + model.Dq @ q[k] + model.Df @ F
        zs[k] = model.Cz @ x + model.Dz @ F
        Fs[k] = F
        F_next = lqg.on_measurement(y, F)
        x = model.A @ x + model.Bq @ q[k] + model.Bf @ F
        F = F_next
    lqg.reset()
    return {"z": zs, "F": Fs}


def _weights_vectors(model: DesignModel, w: DesignWeights) -> tuple[FloatArray, FloatArray]:
    W = np.zeros(len(model.z_names))
    W[:3] = w.acc
    W[model.index("eta")] = w.eta
    W[model.index("mu")] = w.mu
    return W, np.full(4, w.force * 1e-6)


def _evaluate(model: DesignModel, noise_var: FloatArray, w: DesignWeights, q: FloatArray,
              force_limit: float) -> tuple[Lqg, LqrGain, float, dict[str, FloatArray]]:
    W, Rf = _weights_vectors(model, w)
    lqg, gain = build_lqg(model, noise_var, W, Rf, w.road_std, force_limit, w.state_noise)
    sim = simulate_design(model, lqg, q)
    mu = model.index("mu")
    peak_mu = float(np.max(np.abs(sim["z"][:, mu]))) if mu else float("nan")
    return lqg, gain, peak_mu, sim


def design_lqg(model: DesignModel, noise_var: FloatArray, *, method: str = "grey-box",
               weights: DesignWeights | None = None, force_limit: float = 5000.0,
               design_road: FloatArray | None = None, max_iter: int = 12
               ) -> tuple[Lqg, DesignReport]:
    """Design the LQG on ``model``.

    Parameters
    ----------
    model : DesignModel
    noise_var : ndarray, shape (3,)
        IMU noise variance per output (from the calibration).
    method : {"grey-box", "black-box"}
        Grey-box: physical cost with the peak_mu search; black-box: acceleration-only cost with
        the fixed :data:`BLACKBOX_FORCE_WEIGHT`.
    weights : DesignWeights, optional
    force_limit : float
        Actuator saturation, N.
    design_road : ndarray (n, 4), optional
        Road velocities for the search; default :func:`bumpy_road` for the model's wheelbase.
    max_iter : int
        Search budget (designs).
    """
    if not force_limit > 0:
        raise ValueError(f"force_limit={force_limit!r}: expected a force > 0 N")
    w = weights or DesignWeights()
    q = design_road if design_road is not None else bumpy_road(1.0 / model.dt, model.wheelbase)
    if method == "black-box" or not model.index("mu"):
        W = np.asarray(w.acc, dtype=float)[: len(model.z_names)]
        Rf = np.full(4, BLACKBOX_FORCE_WEIGHT * 1e-6)
        lqg, gain = build_lqg(model, noise_var, W, Rf, w.road_std, force_limit, w.state_noise)
        sim = simulate_design(model, lqg, q)
        return lqg, _report(model, replace(w, force=BLACKBOX_FORCE_WEIGHT, mu=0.0), float("nan"),
                            sim, 1, gain)
    if method != "grey-box":
        raise ValueError(f"method={method!r}: expected 'grey-box' or 'black-box'")
    # Raise the deflection weight (doubling) until peak_mu <= target, then bisect (log scale).
    lo: float | None = None
    hi_w = w
    it = 0
    best = _evaluate(model, noise_var, hi_w, q, force_limit)
    it += 1
    while best[2] > w.target_peak_mu and it < max_iter:
        lo = hi_w.mu
        hi_w = replace(hi_w, mu=hi_w.mu * 4.0)
        best = _evaluate(model, noise_var, hi_w, q, force_limit)
        it += 1
    if lo is not None and best[2] <= w.target_peak_mu:
        hi = hi_w.mu
        for _ in range(4):
            if it >= max_iter:
                break
            mid = float(np.sqrt(lo * hi))
            trial = _evaluate(model, noise_var, replace(w, mu=mid), q, force_limit)
            it += 1
            if trial[2] <= w.target_peak_mu:
                hi, best, hi_w = mid, trial, replace(w, mu=mid)
            else:
                lo = mid
    lqg, gain, peak_mu, sim = best
    return lqg, _report(model, hi_w, peak_mu, sim, it, gain)


def _report(model: DesignModel, w: DesignWeights, peak_mu: float, sim: dict[str, FloatArray],
            iterations: int, gain: LqrGain) -> DesignReport:
    rms = {name: float(np.sqrt(np.mean(sim["z"][:, i] ** 2)))
           for i, name in enumerate(model.z_names)}
    return DesignReport(weights=w, peak_mu=peak_mu,
                        peak_force_n=float(np.max(np.abs(sim["F"]))), rms=rms,
                        iterations=iterations, spectral_radius=gain.spectral_radius)
