"""The plant node's settings and its fault-flag bits (the codes are :mod:`bridge.protocol`'s)."""

from __future__ import annotations

from dataclasses import dataclass

from fullcar import ACTUATOR_RATE_LIMIT
from sim.lookahead import LookaheadConfig

BIT_E2E, BIT_CLIP, BIT_POST = 1 << 4, 1 << 5, 1 << 6
#: CTRL_Status FaultFlags bit 6: the controller saw a second talker or a forged frame.
BIT_CTRL_INTRUDER = 1 << 6


@dataclass(frozen=True)
class PlantNodeConfig:
    """Settings of a :class:`PlantNode` (SI units)."""

    rate_hz: float = 500.0
    imu_noise: str | None = None
    seed: int = 0
    cg_shift: float = 0.0
    force_limit: float = 5000.0
    #: N/s (:data:`fullcar.ACTUATOR_RATE_LIMIT`; the built-in LQG's commands respect it)
    force_rate_limit: float = ACTUATOR_RATE_LIMIT
    force_ramp_s: float = 0.04  # fallback to zero and re-engagement, s
    post_disp_limit: float = 0.15
    post_vel_limit: float = 6.5
    timeout_ticks: int = 3
    status_hz: float = 10.0
    log_truth: bool = True
    lookahead: LookaheadConfig | None = None  # the look-ahead sensor (None: none fitted)
