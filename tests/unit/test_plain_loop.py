"""The plain-script baseline speaks the bench's frames: its CRC and counters pass the codec's E2E
check, and its frames decode to what it encoded."""

from __future__ import annotations

import numpy as np

from bench_suite.plain_loop import ACTUATORS, IMU, _db, _encode, crc8
from bridge.codec import Codec, Verdict
from bridge.e2e import data_id_state, e2e_crc


def test_plain_frames_pass_the_codecs_e2e_check() -> None:
    _, msgs, ids = _db()
    ctrl, plant = Codec(node="CONTROLLER"), Codec(node="PLANT")
    rng = np.random.default_rng(3)
    for counter in range(20):
        seq = int(rng.integers(0, 256))
        for name in IMU:
            sig = {"Seq": seq, **{s.name: round(float(rng.uniform(-5, 5)), 2)
                                  for s in msgs[name].signals
                                  if s.name not in ("CRC", "Counter", "Seq")}}
            d = ctrl.decode(_encode(msgs[name], ids[name], counter & 0x0F, sig))
            assert d.verdict is Verdict.OK
            assert d.signals["Seq"] == seq
        for name in ACTUATORS:
            force = float(rng.uniform(-5000, 5000))
            d = plant.decode(_encode(msgs[name], ids[name], counter & 0x0F,
                                     {"ReplySeq": seq, "Force": force, "Mode": 1}))
            assert d.verdict is Verdict.OK
            assert abs(d.signals["Force"] - force) <= 0.125


def test_plain_crc_is_the_bridges() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        data_id = int(rng.integers(0, 65536))
        payload = bytes(rng.integers(0, 256, 8).tolist())
        assert crc8(data_id, payload) == e2e_crc(payload, data_id_state(data_id))
