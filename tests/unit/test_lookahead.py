"""The look-ahead sensor, its LOOKAHEAD frame and the controller's road buffer."""

from __future__ import annotations

import numpy as np
import pytest

from bridge.codec import Codec
from bridge.protocol import LOOKAHEAD_HEIGHT_INVALID, FrameId
from controller.lookahead import LookaheadSample, RoadPreview, sample_from_frame, sample_tick
from sim.lookahead import LookaheadConfig, LookaheadSensor
from sim.roads import make_road


@pytest.mark.parametrize("fd", [False, True])
def test_frame_round_trips_with_e2e(fd: bool) -> None:
    tx, rx = Codec(node="PLANT", fd=fd), Codec(node="CONTROLLER", fd=fd)
    sig = {"Seq": 7, "HeightL": 0.0123, "HeightR": LOOKAHEAD_HEIGHT_INVALID,
           "Speed": 20.0, "Distance": 9.6}
    msg = tx.encode("LOOKAHEAD", sig)
    assert msg.arbitration_id == FrameId.LOOKAHEAD and len(msg.data) == 8
    d = rx.decode(msg)
    assert d.valid
    s = sample_from_frame(d.signals)
    assert s.heights[0] == pytest.approx(0.0123, abs=4e-5)
    assert np.isnan(s.heights[1])  # the raw minimum: a dropout
    assert (s.speed_mps, s.distance_m) == (20.0, pytest.approx(9.625))
    bad = tx.encode("LOOKAHEAD", sig)
    bad.data[3] ^= 0x10
    assert not rx.decode(bad).valid


def test_sensor_sees_the_front_road_ahead() -> None:
    road = make_road("bumpy")
    cfg = LookaheadConfig(distance_m=10.0, sigma_m=0.0, dropout=0.0, latency_s=0.02)
    s = LookaheadSensor(cfg, road, seed=1)
    assert s.effective_m == pytest.approx(9.6)
    ahead = round(9.6 / (20.0 * road.dt)) if hasattr(road, "dt") else 240
    k = 100
    assert s.sample(k) == pytest.approx(tuple(road.z[k + ahead, :2]), abs=1e-9)
    noisy = LookaheadSensor(LookaheadConfig(dropout=0.5), road, seed=1)
    assert np.isnan(noisy.heights).mean() == pytest.approx(0.5, abs=0.05)
    with pytest.raises(ValueError, match="distance"):
        LookaheadConfig(distance_m=20.0).check()


def test_preview_files_heights_by_the_tick_the_wheel_meets_them() -> None:
    dt, V = 0.002, 20.0
    p = RoadPreview(dt, wheelbase=2.68, smooth_s=0.0)
    slope = 0.5  # road height rising 0.5 m/s under the wheel: velocity 0.5 m/s
    D = 4.0  # 100 ticks ahead
    for k in range(400):
        p.add(k, LookaheadSample(np.full(2, slope * (k + 100) * dt), V, D))
    v = p.velocities(300, 50)
    assert v[:, :2] == pytest.approx(np.full((50, 2), slope))
    assert v[:, 2:] == pytest.approx(np.full((50, 2), slope))  # the rear: 67 ticks later
    assert np.all(p.velocities(600, 10)[:, :2] == 0)  # beyond the sensor's last height
    assert sample_tick(300, 300 & 0xFF) == 300 and sample_tick(300, 299 & 0xFF) == 299
