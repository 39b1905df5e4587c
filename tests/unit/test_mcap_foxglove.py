"""The MCAP as Foxglove reads it: ``/events`` as ``foxglove.Log`` (checked against the schema the
foxglove-sdk package publishes), ``/plant/truth`` by name, and the live view over the Foxglove
WebSocket protocol, served from the writer process."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import can
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from _foxglove_checks import (
    check_file_schemas,
    check_foxglove_log,
    read_mcap,
    receive_live,
)

from bridge.dbc import load_database
from bridge.mcap_events import LOG_LEVELS
from bridge.mcap_log import McapLogger
from bridge.mcap_proc import ProcessLog
from sim.truth import TOPIC, TRUTH_FIELDS, declare

T0_NS = 1_797_000_000_123_456_789


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _imu_frames(n: int, t0: float) -> list[can.Message]:
    m = load_database().get_message_by_name("IMU_Z")
    frames = []
    for k in range(n):
        sig = {s.name: 0 for s in m.signals}
        sig[m.signals[0].name] = k % 8
        frames.append(can.Message(timestamp=t0 + k * 1e-3, arbitration_id=m.frame_id,
                                  is_extended_id=m.is_extended_frame,
                                  data=m.encode(sig, strict=False)))
    return frames


def test_events_are_foxglove_log_messages_with_levels_and_fields(tmp_path: Path) -> None:
    path = tmp_path / "e.mcap"
    with McapLogger(path, node="plant") as log:
        log.log_event("plant_start", T0_NS, rate_hz=500.0)
        log.log_event("actuator_timeout", T0_NS + 1, tick=7, actuator="FL")
        log.log_event("actuator_recovered", T0_NS + 2, tick=9, actuator="FL")
        log.log_event("bus_error", T0_NS + 3, error="interface gone", message="clash")
        log.log_event("note", T0_NS + 4, level="debug", requested=[1.5, -2.0])
    topics = read_mcap(path)["topics"]
    check_file_schemas(topics)
    events = topics["/events"][2]
    assert [e["kind"] for e in events] == ["plant_start", "actuator_timeout",
                                           "actuator_recovered", "bus_error", "note"]
    assert [e["level"] for e in events] == [LOG_LEVELS[n] for n in
                                            ("info", "warning", "info", "error", "debug")]
    assert {e["name"] for e in events} == {"plant"}
    assert events[1]["timestamp"] == {"sec": T0_NS // 10**9, "nsec": T0_NS % 10**9 + 1}
    assert events[2]["actuator"] == "FL" and events[2]["tick"] == 9
    assert events[2]["message"] == "actuator_recovered: actuator=FL, tick=9"
    assert events[3]["event_message"] == "clash"  # a Log field name is not overwritten
    assert events[4]["requested"] == [1.5, -2.0]


def test_a_broken_log_message_fails_the_check() -> None:
    good = {"timestamp": {"sec": 1, "nsec": 2}, "level": 2, "message": "m", "name": "n",
            "file": "", "line": 0}
    check_foxglove_log(good)
    for bad in ({**good, "level": 9}, {**good, "timestamp": 1.5}, {**good, "line": "0"},
                {k: v for k, v in good.items() if k != "name"}):
        with pytest.raises(AssertionError):
            check_foxglove_log(bad)


def test_truth_rows_have_named_fields_through_the_writer_process(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    log = ProcessLog(path, node="plant")
    declare(log)
    rows = [[k, k * 2e-3, 2, *[0.001 * (k + i) for i in range(len(TRUTH_FIELDS) - 3)]]
            for k in range(20)]
    for k, row in enumerate(rows):
        log.log_row(TOPIC, row, T0_NS + k)
    log.log_event("plant_stop", T0_NS + 99, ticks=20)
    log.close()
    topics = read_mcap(path)["topics"]
    check_file_schemas(topics)
    name, schema, msgs = topics[TOPIC]
    assert name == "suspension_bench.PlantTruth"
    assert list(schema["properties"]) == list(TRUTH_FIELDS)
    assert "[N]" in schema["properties"]["F_fl"]["description"]
    assert [list(m) for m in msgs] == [list(TRUTH_FIELDS)] * 20
    assert [list(m.values()) for m in msgs] == rows
    assert {"defl_fl", "tyre_rr", "zs_dot", "q_fl", "F_rr", "imu_az"} <= set(msgs[0])


def test_live_view_serves_the_same_decoded_topics_from_the_writer(tmp_path: Path) -> None:
    port = _free_port()
    path = tmp_path / "live.mcap"
    log = ProcessLog(path, decoded=True, node="plant", foxglove_port=port)
    declare(log)
    t0 = time.time()
    want = {"/can/frames", "/can/decoded/IMU_Z", "/events", TOPIC}
    import threading

    stop = threading.Event()

    def feed() -> None:  # records keep coming while the client connects
        k = 0
        while not stop.is_set() and k < 20_000:
            for m in _imu_frames(1, t0 + k * 1e-3):
                m.data = m.data
                log.log_tx(m)
            log.log_row(TOPIC, [k, k * 2e-3, 2, *[0.5] * (len(TRUTH_FIELDS) - 3)],
                        time.time_ns())
            if k % 50 == 0:
                log.log_event("actuator_recovered", tick=k, actuator="RR")
            k += 1
            time.sleep(0.002)

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    try:
        got = receive_live(port, want, need=3, timeout=30.0)
    finally:
        stop.set()
        th.join()
        log.close()
    assert all(len(got[t]) >= 3 for t in want), {t: len(v) for t, v in got.items()}
    for _, rec in got["/events"]:
        check_foxglove_log(rec)
        assert rec["kind"] == "actuator_recovered" and rec["actuator"] == "RR"
    sig = load_database().get_message_by_name("IMU_Z").signals[0].name
    assert all(sig in rec for _, rec in got["/can/decoded/IMU_Z"])
    assert all(rec["imu_az"] == 0.5 and rec["tick"] >= 0 for _, rec in got[TOPIC])
    # the same messages are in the file
    file_truth = read_mcap(path)["topics"][TOPIC][2]
    ticks = {r["tick"] for r in file_truth}
    assert {rec["tick"] for _, rec in got[TOPIC]} <= ticks
