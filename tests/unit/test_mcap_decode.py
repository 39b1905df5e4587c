"""The writer process decodes what the node logged raw: the same values as cantools, only for
frames whose payload can be trusted, on ``/can/decoded/<Message>`` right after each frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from bridge.codec import Codec
from bridge.dbc import load_database
from bridge.mcap_decode import FrameDecoder
from bridge.mcap_proc import ProcessLog
from bridge.mcap_records import FRAMES_TOPIC


def test_values_are_cantools_values_on_random_payloads() -> None:
    db = load_database()
    dec = FrameDecoder(db)
    rng = np.random.default_rng(7)
    for m in db.messages:
        if m.is_multiplexed():
            continue
        for _ in range(50):
            data = bytes(rng.integers(0, 256, m.length).tolist())
            got = dec.decode(m.frame_id, m.is_extended_frame, False, False, data, "ok")
            assert got is not None
            want = {k: float(v) for k, v in m.decode(data, decode_choices=False).items()}
            assert got == (m.name, want)


def test_untrusted_frames_are_not_decoded() -> None:
    db = load_database()
    dec = FrameDecoder(db)
    m = db.get_message_by_name("ACT_FL")
    data = bytes(m.length)
    for verdict in ("crc_error", "wrong_length", "decode_error", "secoc_forged"):
        assert dec.decode(m.frame_id, False, False, False, data, verdict) is None
    assert dec.decode(m.frame_id, False, False, False, data[:-1], None) is None  # short
    assert dec.decode(m.frame_id, False, True, False, data, None) is None  # remote frame
    assert dec.decode(0x7FF, False, False, False, data, None) is None  # unknown ID
    assert dec.decode(m.frame_id, False, False, False, data, "repeated") is not None


def test_process_log_writes_both_topics(tmp_path: Path) -> None:
    plant = Codec(node="PLANT")
    frames = [plant.encode("IMU_Z", {"Seq": i, "AccelZ": 9.81 + 0.01 * i, "YawRate": 0.0})
              for i in range(5)]
    log = ProcessLog(tmp_path / "d.mcap", decoded=True)
    for i, msg in enumerate(frames):
        log.log_frame(msg, "tx" if i % 2 else "rx", None if i % 2 else
                      ("crc_error" if i == 2 else "ok"))
    log.close()
    with (tmp_path / "d.mcap").open("rb") as fh:
        got = [(ch.topic, m.log_time, json.loads(m.data))
               for _, ch, m in make_reader(fh).iter_messages(log_time_order=False)]
    assert [t for t, _, _ in got] == [FRAMES_TOPIC, "/can/decoded/IMU_Z", FRAMES_TOPIC,
                                      "/can/decoded/IMU_Z", FRAMES_TOPIC, FRAMES_TOPIC,
                                      "/can/decoded/IMU_Z", FRAMES_TOPIC, "/can/decoded/IMU_Z"]
    decoded = [(t_ns, rec) for topic, t_ns, rec in got if topic != FRAMES_TOPIC]
    want = [i for i in range(5) if i != 2]
    assert [int(rec["Seq"]) for _, rec in decoded] == want
    assert [abs(rec["AccelZ"] - (9.81 + 0.01 * i)) < 0.003 for (_, rec), i in
            zip(decoded, want, strict=True)] == [True] * 4
    frame_times = {t_ns for topic, t_ns, _ in got if topic == FRAMES_TOPIC}
    assert {t_ns for t_ns, _ in decoded} <= frame_times
