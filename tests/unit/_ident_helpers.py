"""Shared helpers for the identification tests: the true full-car model simulated directly."""

from __future__ import annotations

import numpy as np
import scipy.signal

import fullcar

RATE = 500.0
REALISTIC_STD = np.array([0.0093, 1.38e-3, 1.38e-3])


def true_model() -> fullcar.StateSpace:
    return fullcar.linear_imu_model(fullcar.FullCarParams(), 1.0 / RATE)


def measure(model: fullcar.StateSpace, u: np.ndarray, std: np.ndarray, seed: int) -> np.ndarray:
    """IMU outputs [az (+9.81 bias), q, p] for inputs u, with seeded white noise."""
    _, y, _ = scipy.signal.dlsim((model.A, model.B, model.C, model.D, model.dt), u)
    y = np.asarray(y) + np.random.default_rng(seed).standard_normal(y.shape) * std
    y[:, 0] += 9.81
    return y
