"""Skyhook damping, the classic baseline: each actuator pushes against its corner's absolute
vertical velocity, ``F_i = -c_i v_i``, as if a damper hung the body from the sky.

The IMU gives the pitch and roll rates directly; the heave velocity is the vertical acceleration
integrated through a leaky integrator (a 0.2 Hz high-pass: no drift), its gravity and bias
tracked by a slow low-pass from the first sample. Gains from the nominal vehicle: a damping ratio
``zeta`` (option ``zeta``, default 0.7) on each corner's share of the sprung mass.

Run: ``bench simulate --controller examples.skyhook:Skyhook`` (or ``bench control``).
"""

from __future__ import annotations

import numpy as np

from controller import ControllerSetup
from fullcar import corner_matrix


class Skyhook:
    """Skyhook on the four corners (the :class:`controller.Controller` protocol)."""

    def __init__(self, setup: ControllerSetup) -> None:
        p, self.dt, self.limit = setup.nominal, setup.dt, setup.force_limit
        zeta = float(setup.options.get("zeta", 0.7))
        share = np.array([p.b, p.b, p.a, p.a]) / (2.0 * (p.a + p.b))  # static mass per corner
        k = np.array([p.kf, p.kf, p.kr, p.kr])
        self.c = 2.0 * zeta * np.sqrt(k * p.ms * share)  # N s/m
        self.T = corner_matrix(p)  # [zs', theta', phi'] -> corner velocities
        self.lever = np.array([p.ex, -p.ey])  # zs' = v_imu + ex theta' - ey phi'
        self.leak = np.exp(-2 * np.pi * 0.2 * self.dt)
        self.bias_gain = self.dt / 2.0  # 2 s time constant
        self.new_sequence("road_test")

    def new_sequence(self, kind: str) -> None:
        self.v_imu, self.g = 0.0, None

    def on_sample(self, k: int, imu: np.ndarray) -> np.ndarray:
        az, q, p = imu[2], imu[4], imu[3]
        self.g = az if self.g is None else self.g + self.bias_gain * (az - self.g)
        self.v_imu = self.leak * self.v_imu + self.dt * (az - self.g)
        body = np.array([self.v_imu + self.lever @ (q, p), q, p])
        return np.clip(-self.c * (self.T @ body), -self.limit, self.limit)

    def on_missing(self, k: int) -> np.ndarray:
        return np.zeros(4)  # no sample: no estimate worth acting on
