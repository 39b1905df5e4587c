"""The plant: the true full-car model stepped by exact ZOH, its IMU, and the truth it records.

Timeline (docs/CONTRACTS.md): at tick ``k`` (``t_k = k*dt``) the inputs ``u_k = [q_k; F_k]`` are
held over ``[t_k, t_k+1)``; the IMU is sampled from ``x_k`` and ``u_k`` (accelerations feel
``F_k`` through ``D``): ``y_k``; then ``x_k+1 = Ad x_k + Bd u_k`` (``fullcar.discretize_zoh``, exact
for held inputs).

The integrated state is the model's 15 states (fullcar order) augmented with the body pose
``[zs, theta, phi]`` (integrals of ``x9..x11``) and the road heights ``z_r`` (integrals of ``q``,
relative to the start), 22 in all, so that the attitude the IMU's gravity needs is exact too.
The ZOH loop is written here (a matrix-vector product per tick); everything else is numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

import fullcar
from sim.imu import Imu, truth_sample
from sim.vehicle import VehicleParams

FloatArray = NDArray[np.float64]
N_AUG = fullcar.N_STATES + 3 + 4
_ROW_WIDTH = 1 + N_AUG + 8 + 3 + 1 + 6 + 6  # t, state, inputs, acc_cg, az_imu, truth, imu


@dataclass(frozen=True)
class PlantTrace:
    """Everything the plant did, one row per tick (``N`` ticks), SI units.

    Attributes
    ----------
    t : (N,) s
    x : (N, 15) model states at the start of each tick (fullcar order)
    pose : (N, 3) ``[zs, theta, phi]`` (m, rad)
    road : (N, 4) road heights FL FR RL RR relative to the start (m)
    q, forces : (N, 4) inputs held over each tick (m/s, N)
    acc_cg : (N, 3) ``[zs'', theta'', phi'']`` at the CG (m/s^2, rad/s^2)
    az_imu : (N,) vertical acceleration at the IMU, gravity removed, linear (m/s^2):
        ``zs'' - ex theta'' + ey phi''`` (the paper's ``z_m''``)
    imu_truth, imu : (N, 6) noise-free and measured IMU samples ``[ax, ay, az, p, q, r]``
    """

    t: FloatArray
    x: FloatArray
    pose: FloatArray
    road: FloatArray
    q: FloatArray
    forces: FloatArray
    acc_cg: FloatArray
    az_imu: FloatArray
    imu_truth: FloatArray
    imu: FloatArray

    @property
    def susp_defl(self) -> FloatArray:
        """Suspension deflections x1..x4, (N, 4) m."""
        return self.x[:, 0:4]

    @property
    def tyre_defl(self) -> FloatArray:
        """Tyre deflections x5..x8, (N, 4) m."""
        return self.x[:, 4:8]


class Plant:
    """The true vehicle at a fixed rate.

    Parameters
    ----------
    vehicle : VehicleParams
    rate_hz : float
        Tick rate, Hz.
    imu_noise : str or None
        Noise profile override (``None``: the vehicle file's).
    seed : int
        IMU noise seed.
    cg_shift : float
        The true CG sits ``cg_shift*a`` forward and ``cg_shift*w`` left of where the vehicle file
        puts it (see :meth:`VehicleParams.with_cg_shift`); the IMU stays bolted where it was.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        rate_hz: float = 500.0,
        imu_noise: str | None = None,
        seed: int = 0,
        cg_shift: float = 0.0,
    ) -> None:
        if not (isinstance(rate_hz, (int, float)) and rate_hz > 0 and np.isfinite(rate_hz)):
            raise ValueError(f"plant rate {rate_hz!r} Hz: expected a finite value > 0")
        self.nominal = vehicle
        self.vehicle = vehicle.with_cg_shift(cg_shift).with_noise(imu_noise)
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        p = self.params = self.vehicle.params
        A, B = fullcar.continuous_model(p)
        self.A, self.B = A, B
        Aa = np.zeros((N_AUG, N_AUG))
        Ba = np.zeros((N_AUG, fullcar.N_INPUTS))
        Aa[:15, :15], Ba[:15] = A, B
        Aa[15:18, 8:11] = np.eye(3)  # pose' = body rates
        Ba[18:22, 0:4] = np.eye(4)  # road' = q
        self.Ad, self.Bd = fullcar.discretize_zoh(Aa, Ba, self.dt)
        self.Cb, self.Db = fullcar.body_acceleration_output(p)
        lever = np.array([1.0, -p.ex, p.ey])
        self.c_az, self.d_az = lever @ self.Cb, lever @ self.Db
        self._C4, self._D4 = np.vstack([self.Cb, self.c_az]), np.vstack([self.Db, self.d_az])
        self.imu = Imu((p.ex, p.ey, p.ez), self.rate_hz, self.vehicle.imu_noise,
                       self.vehicle.imu_bias, seed)
        #: Whether :meth:`tick` adds its row to the trace (a node that idles for hours turns it
        #: off: a row is 376 bytes, 1.4 GB an hour at 1 kHz).
        self.record = True
        self.reset()

    def reset(self) -> None:
        """Back to rest at tick 0, recorder emptied, noise restarted."""
        self.k = 0
        self.s = np.zeros(N_AUG)
        self.imu.reset()
        # a new buffer, not the old one emptied: a trace handed out keeps its rows
        self._buf: FloatArray = np.empty((0, _ROW_WIDTH))
        self._n = 0

    def reserve(self, n_rows: int) -> None:
        """Make room for ``n_rows`` recorded ticks in all (a node calls it at a road test's
        start, so no tick copies the record to grow it). Pages are touched only when written."""
        if n_rows > self._buf.shape[0]:
            buf = np.empty((int(n_rows), _ROW_WIDTH))
            buf[:self._n] = self._buf[:self._n]
            self._buf = buf

    @property
    def state(self) -> FloatArray:
        """The 15 model states now, (15,)."""
        return self.s[:15].copy()

    def _outputs(self, S: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        acc = S[:, :15] @ self.Cb.T + U @ self.Db.T
        az = S[:, :15] @ self.c_az + U @ self.d_az
        return acc, az, self.imu.truth(S[:, 15:18], S[:, 8:11], acc)

    def tick(self, q: ArrayLike, forces: ArrayLike) -> FloatArray:
        """One tick: sample the IMU from ``x_k`` and ``(q_k, F_k)``, then integrate.

        Parameters
        ----------
        q : (4,) road vertical velocities FL FR RL RR held over this tick, m/s
        forces : (4,) actuator forces held over this tick, N

        Returns
        -------
        ndarray, shape (6,)
            The measured IMU sample ``y_k`` ``[ax, ay, az, p, q, r]``.
        """
        u = np.concatenate([_vec4(q, "q"), _vec4(forces, "forces")])
        s = self.s
        out = self._C4 @ s[:15] + self._D4 @ u  # acc (3,) and az, one product (time: a tick)
        acc = out[:3]
        az = float(out[3])
        sl, al = s.tolist(), acc.tolist()  # plain floats: numpy scalars cost 3x in truth_sample
        truth: FloatArray = np.array(truth_sample(sl[15:18], sl[8:11], al, self.imu.r))
        noise = self.imu.sigma * self.imu.rng.standard_normal(6)
        y = truth + self.imu.bias + noise
        if self.record:
            n = self._n
            if n == self._buf.shape[0]:
                self.reserve(max(1024, 2 * n))
            np.concatenate([[self.k * self.dt], self.s, u, acc, [az], truth, y], out=self._buf[n])
            self._n = n + 1
        self.s = self.Ad @ self.s + self.Bd @ u
        self.k += 1
        return y

    def trace(self) -> PlantTrace:
        """What the ticks so far recorded: views of the record, not a copy (one copy of a 30 s
        road's 11 MB held the GIL ~20 ms, 20 ticks of a 1 kHz loop). Rows once written never
        change: ticks only append and :meth:`reset` starts a new record."""
        return _trace_from(self._buf[:self._n])

    def run(self, q_seq: ArrayLike, f_seq: ArrayLike | None = None) -> PlantTrace:
        """Whole-road batch run from rest (same numbers as ``reset()`` + ``tick()`` per row).

        Parameters
        ----------
        q_seq : (N, 4) road velocities, m/s
        f_seq : (N, 4) forces, N (``None``: passive, zeros)
        """
        Q = np.asarray(q_seq, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != 4:
            raise ValueError(f"road velocities shape {Q.shape}: expected (N, 4)")
        F = np.zeros_like(Q) if f_seq is None else np.asarray(f_seq, dtype=float)
        if F.shape != Q.shape:
            raise ValueError(f"forces shape {F.shape}: expected {Q.shape} like the road")
        self.reset()
        U = np.hstack([Q, F])
        n = U.shape[0]
        BU = U @ self.Bd.T
        S = np.empty((n, N_AUG))
        s = np.zeros(N_AUG)
        AdT = self.Ad.T
        for k in range(n):
            S[k] = s
            s = s @ AdT + BU[k]
        self.s = s
        self.k = n
        acc, az, truth = self._outputs(S, U)
        y = truth + self.imu.bias + self.imu.sigma * self.imu.rng.standard_normal(truth.shape)
        t = np.arange(n) * self.dt
        rows = np.hstack([t[:, None], S, U, acc, az[:, None], truth, y])
        self._buf, self._n = rows, n
        return _trace_from(rows)


def _vec4(v: ArrayLike, name: str) -> FloatArray:
    arr = v if type(v) is np.ndarray and v.dtype == np.float64 else np.asarray(v, dtype=float)
    if arr.shape != (4,):
        arr = arr.reshape(-1)
    if arr.shape != (4,) or not np.isfinite(arr).all():
        raise ValueError(f"plant input {name}={v!r}: expected 4 finite values FL FR RL RR")
    return arr


def _trace_from(rows: FloatArray) -> PlantTrace:
    c = 1
    S = rows[:, c:c + N_AUG]
    c += N_AUG
    U = rows[:, c:c + 8]
    c += 8
    acc = rows[:, c:c + 3]
    c += 3
    az = rows[:, c]
    c += 1
    return PlantTrace(
        t=rows[:, 0], x=S[:, :15], pose=S[:, 15:18], road=S[:, 18:22], q=U[:, :4],
        forces=U[:, 4:], acc_cg=acc, az_imu=az, imu_truth=rows[:, c:c + 6],
        imu=rows[:, c + 6:c + 12],
    )


def simulate_passive(
    vehicle: VehicleParams, q_seq: ArrayLike, rate_hz: float = 500.0, cg_shift: float = 0.0
) -> PlantTrace:
    """The passive vehicle (no forces) over a road's velocity sequence (N, 4)."""
    return Plant(vehicle, rate_hz=rate_hz, cg_shift=cg_shift).run(q_seq)
