"""The look-ahead road sensor: road height ahead of each front wheel (a camera or lidar).

At tick ``k`` the sensor reports what it measured ``latency_s`` earlier at ``distance_m`` ahead of
each front wheel: the road height at the point the front wheel (FL, FR) reaches
``D / V`` after tick ``k``, ``D = distance_m - V latency_s`` (the frame says ``D``, so the
controller need not know the latency), with white Gaussian noise ``sigma_m`` and, per sample,
a dropout of probability ``dropout`` (no valid height: the frame's invalid value). The car
reaches a road test's start at speed, so the sensor has already seen the road between the
wheels and ``D``: at tick 0 that profile goes first, one frame per 0.25 m, nearest first
(``Distance`` says where each height is; 40 frames for 10 m, ~5 ms of a 1 Mbit/s bus). Heights come
from the road's front tracks (linear interpolation between ticks; beyond the road's end the last
height). The defaults are a camera-class sensor: 10 m ahead, 3 mm noise, 20 ms latency, 1 %
dropout. Noise and dropouts are seeded per road test (``seed`` and the test's seed).

``LOOKAHEAD`` (dbc/suspension.dbc) carries one sample per tick on both bus profiles, sent after
the tick's IMU frames. Written by hand: a few lines of interpolation and noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge.protocol import LOOKAHEAD_HEIGHT_INVALID, LOOKAHEAD_HEIGHT_STEP
from sim.roads import Road

#: Spacing of the approach profile sent at a road test's tick 0, m.
APPROACH_STEP_M = 0.25
_H_MAX = -LOOKAHEAD_HEIGHT_INVALID - LOOKAHEAD_HEIGHT_STEP
_H_MIN = LOOKAHEAD_HEIGHT_INVALID + LOOKAHEAD_HEIGHT_STEP  # the minimum means "no height"


@dataclass(frozen=True)
class LookaheadConfig:
    """Settings of the look-ahead sensor (SI units).

    Attributes
    ----------
    distance_m : float
        How far ahead of the front wheels it measures, m (0 < d <= 15.9).
    sigma_m : float
        Height noise std, m.
    dropout : float
        Probability that a sample has no valid height, 0..1.
    latency_s : float
        Age of a sample when it is sent, s (its distance shrinks by ``V latency_s``).
    """

    distance_m: float = 10.0
    sigma_m: float = 0.003
    dropout: float = 0.01
    latency_s: float = 0.02

    def check(self) -> LookaheadConfig:
        """Self, or ValueError naming the bad setting."""
        if not 0 < self.distance_m <= 15.9:
            raise ValueError(f"look-ahead distance {self.distance_m!r} m: expected 0 < d <= 15.9")
        if not self.sigma_m >= 0:
            raise ValueError(f"look-ahead noise {self.sigma_m!r} m: expected >= 0")
        if not 0 <= self.dropout < 1:
            raise ValueError(f"look-ahead dropout {self.dropout!r}: expected 0 <= p < 1")
        if not self.latency_s >= 0:
            raise ValueError(f"look-ahead latency {self.latency_s!r} s: expected >= 0")
        return self


def _frame(k: int, hl: float, hr: float, speed: float,
           distance: float) -> tuple[str, dict[str, float]]:
    hl, hr = (LOOKAHEAD_HEIGHT_INVALID if h != h else min(max(h, _H_MIN), _H_MAX)
              for h in (hl, hr))
    return ("LOOKAHEAD", {"Seq": k & 0xFF, "HeightL": hl, "HeightR": hr, "Speed": speed,
                          "Distance": distance})


class LookaheadSensor:
    """One road test's look-ahead samples (see the module docstring).

    Parameters
    ----------
    config : LookaheadConfig
    road : Road
    seed : int
        Seed of the noise and the dropouts.
    """

    def __init__(self, config: LookaheadConfig, road: Road, seed: int = 0) -> None:
        self.cfg = config.check()
        self.speed = float(road.speed_mps)
        self.effective_m = max(config.distance_m - self.speed * config.latency_s, 0.0)
        t = road.t
        ahead = t + self.effective_m / self.speed
        self.heights = np.column_stack([np.interp(ahead, t, road.z[:, i]) for i in (0, 1)])
        rng = np.random.default_rng([seed, 0x10A4])
        n = t.shape[0]
        self.heights += config.sigma_m * rng.standard_normal((n, 2))
        lost = rng.random((n, 2)) < config.dropout
        self.heights[lost] = np.nan
        # what it saw on the approach: the road between the wheels and D at tick 0
        self.approach_m = np.arange(APPROACH_STEP_M, self.effective_m - 1e-9, APPROACH_STEP_M)
        m = self.approach_m.shape[0]
        self.approach = np.column_stack([np.interp(self.approach_m / self.speed, t,
                                                   road.z[:, i]) for i in (0, 1)])
        self.approach += config.sigma_m * rng.standard_normal((m, 2))
        self.approach[rng.random((m, 2)) < config.dropout] = np.nan

    def sample(self, k: int) -> tuple[float, float]:
        """Heights ahead of FL and FR sent with tick ``k``, m (NaN: no valid height)."""
        i = min(k, self.heights.shape[0] - 1)
        return float(self.heights[i, 0]), float(self.heights[i, 1])

    def frames(self, k: int) -> list[tuple[str, dict[str, float]]]:
        """The ``LOOKAHEAD`` frames of tick ``k`` (``Seq = k mod 256``): one, and at tick 0
        first the approach profile (nearest first, every :data:`APPROACH_STEP_M`)."""
        out = ([_frame(0, hl, hr, self.speed, d)
                for (hl, hr), d in zip(self.approach.tolist(), self.approach_m.tolist(),
                                       strict=True)] if k == 0 else [])
        out.append(_frame(k, *self.sample(k), self.speed, self.effective_m))
        return out

    def info(self) -> dict[str, Any]:
        """The settings, for the road test's start event."""
        return {"distance_m": self.cfg.distance_m, "sigma_m": self.cfg.sigma_m,
                "dropout": self.cfg.dropout, "latency_s": self.cfg.latency_s,
                "effective_m": self.effective_m}


def lookahead_sensor(config: LookaheadConfig | None, road: Road,
                     test_info: dict[str, Any]) -> LookaheadSensor | None:
    """The sensor of a road test (None without one), seeded by the test's seed."""
    return None if config is None else LookaheadSensor(config, road,
                                                       int(test_info.get("seed", 0)))
