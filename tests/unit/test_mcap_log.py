"""McapLogger output read back with the ``mcap`` package, and the python-can .mcap plugins."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from bridge.logs import read_frames
from bridge.mcap_io import McapCanReader, McapCanWriter
from bridge.mcap_log import McapLogger
from bridge.mcap_records import DECODED_PREFIX, FRAMES_TOPIC, seconds_to_ns

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures" / "real-logs"

TINY_DBC = """VERSION ""
NS_ :
BS_:
BU_: PLANT CTRL
BO_ 256 WheelAccel: 4 PLANT
 SG_ AccelFL : 0|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
 SG_ AccelFR : 16|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
BO_ 512 Command: 3 CTRL
 SG_ ForceFL : 0|16@1- (0.1,0) [-3000|3000] "N" PLANT
 SG_ Mode : 16|8@1+ (1,0) [0|3] "" PLANT
"""


@pytest.fixture()
def db(tmp_path: Path) -> cantools.database.Database:
    p = tmp_path / "tiny.dbc"
    p.write_text(TINY_DBC)
    db = cantools.database.load_file(str(p))
    assert isinstance(db, cantools.database.can.Database)
    return db


def _frame(db: cantools.database.Database, name: str, t: float, **sig: float) -> can.Message:
    m = db.get_message_by_name(name)
    return can.Message(timestamp=t, arbitration_id=m.frame_id, is_extended_id=False,
                       data=m.encode(sig))


def test_logger_topics_schemas_and_decoded_scalars(tmp_path: Path, db) -> None:
    path = tmp_path / "node.mcap"
    t0 = 1_700_000_000.123456
    with McapLogger(path, db=db) as log:
        log.metadata("run", {"vehicle": "sedan", "seed": "7"})
        log.attach("suspension.dbc", TINY_DBC.encode(), "text/x-dbc")
        log.log_event("phase", phase="identify")
        for k in range(10):
            log.on_message_received(_frame(db, "WheelAccel", t0 + k * 1e-3,
                                           AccelFL=0.5 * k, AccelFR=-0.25 * k))
        log.log_tx(_frame(db, "Command", t0 + 0.02, ForceFL=120.0, Mode=2))
        log.log_record("/sim/truth", {"z_body": 0.01, "z_wheel": [1.0, 2.0, 3.0, 4.0]},
                       t_ns=seconds_to_ns(t0))
        log.on_message_received(can.Message(timestamp=t0, arbitration_id=0x7FF, data=b"\x01"))
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        topics = {c.topic: c for c in summary.channels.values()}
        assert {c.message_encoding for c in topics.values()} == {"json"}
        assert {FRAMES_TOPIC, "/events", "/sim/truth", DECODED_PREFIX + "WheelAccel",
                DECODED_PREFIX + "Command"} <= set(topics)
        for name in ("WheelAccel", "Command"):
            ch = topics[DECODED_PREFIX + name]
            schema = json.loads(summary.schemas[ch.schema_id].data)
            sigs = [s.name for s in db.get_message_by_name(name).signals]
            assert sorted(schema["properties"]) == sorted(sigs)
            assert all(p["type"] == "number" for p in schema["properties"].values())
        accel_ch = topics[DECODED_PREFIX + "WheelAccel"]
        accel_schema = json.loads(summary.schemas[accel_ch.schema_id].data)
        assert "m/s^2" in accel_schema["properties"]["AccelFL"]["description"]
        assert "-30" in accel_schema["properties"]["AccelFL"]["description"]
        decoded = []
        frames = []
        for _schema, ch, msg in reader.iter_messages(log_time_order=False):
            body = json.loads(msg.data)
            if ch.topic == DECODED_PREFIX + "WheelAccel":
                assert set(body) == {"AccelFL", "AccelFR"}
                assert all(isinstance(v, float) for v in body.values())
                decoded.append(body)
            if ch.topic == FRAMES_TOPIC:
                assert msg.log_time == body["t_ns"]
                frames.append(body)
        assert [d["AccelFL"] for d in decoded] == pytest.approx([0.5 * k for k in range(10)])
        assert [f["direction"] for f in frames].count("tx") == 1
        assert len(frames) == 12
        assert abs(frames[0]["t_ns"] - 1_700_000_000_123_456_000) <= 1
        assert frames[0]["t_ns"] / 10**9 == t0  # the float timestamp comes back exactly
        atts = list(reader.iter_attachments())
        assert atts[0].name == "suspension.dbc" and atts[0].data == TINY_DBC.encode()
        meta = list(reader.iter_metadata())
        assert meta[0].name == "run" and meta[0].metadata["seed"] == "7"


def test_decoder_callback_and_verdict(tmp_path: Path) -> None:
    def decoder(msg: can.Message) -> tuple[str | None, dict[str, float], str]:
        return "Fake", {"x": float(msg.data[0])}, "ok" if msg.data[0] % 2 == 0 else "bad_crc"

    path = tmp_path / "cb.mcap"
    with McapLogger(path, decoder=decoder) as log:
        for k in range(4):
            log.on_message_received(can.Message(timestamp=1.0 + k, arbitration_id=1, data=[k]))
    with path.open("rb") as f:
        msgs = [(c.topic, json.loads(m.data)) for _, c, m in
                make_reader(f).iter_messages(log_time_order=False)]
    assert [b["e2e"] for t, b in msgs if t == FRAMES_TOPIC] == ["ok", "bad_crc", "ok", "bad_crc"]
    assert [b["x"] for t, b in msgs if t == "/can/decoded/Fake"] == [0.0, 1.0, 2.0, 3.0]


def test_close_idempotent_and_on_exception(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with pytest.raises(RuntimeError), McapLogger(path) as log:
        log.on_message_received(can.Message(timestamp=1.0, arbitration_id=5))
        raise RuntimeError("node crashed")
    assert log.closed
    log.close()
    log.on_message_received(can.Message(timestamp=2.0, arbitration_id=5))  # dropped quietly
    frames, rep = read_frames(path)
    assert rep.complete and len(frames) == 1


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="compression"):
        McapLogger(tmp_path / "a.mcap", compression="brotli")
    with pytest.raises(ValueError, match="topic"), McapLogger(tmp_path / "b.mcap") as log:
        log.log_record("/can/frames", {"a": 1.0}, 0)


def test_python_can_entry_points_round_trip(tmp_path: Path) -> None:
    src = list(can.LogReader(str(FIXTURES / "logfile.asc")))
    path = tmp_path / "pc.mcap"
    writer = can.Logger(str(path))
    assert isinstance(writer, McapCanWriter)
    with writer:
        for m in src:
            writer.on_message_received(m)
    reader = can.LogReader(str(path))
    assert isinstance(reader, McapCanReader)
    back = list(reader)
    assert len(back) == len(src) == 20
    for a, b in zip(src, back, strict=True):
        assert a.equals(b, timestamp_delta=None) and a.timestamp == b.timestamp
        assert a.is_rx == b.is_rx


def test_can_player_plays_mcap(tmp_path: Path) -> None:
    path = tmp_path / "play.mcap"
    with can.Logger(str(path)) as w:
        for k in range(5):
            w.on_message_received(can.Message(timestamp=10 + k * 0.001, arbitration_id=0x100 + k))
    out = subprocess.run(
        [sys.executable, "-m", "can.player", "-i", "virtual", "-c", "x", "-v", str(path)],
        capture_output=True, text=True, timeout=30,
    )
    assert out.returncode == 0, out.stderr
    assert sum("ID:" in line for line in out.stdout.splitlines()) == 5


def test_can_logger_writes_mcap_and_closes_on_sigint(tmp_path: Path) -> None:
    path = tmp_path / "logger.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "virtual", "-c", "x", "-f", str(path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 15
    while not path.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=15)
    frames, rep = read_frames(path)
    assert rep.complete, rep
    assert frames == []


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    t=st.floats(min_value=0.0, max_value=2e9, allow_nan=False),
    ident=st.integers(0, 0x1FFFFFFF),
    flags=st.tuples(*[st.booleans()] * 6),
    data=st.binary(max_size=64),
    channel=st.one_of(st.none(), st.text(max_size=8), st.integers(0, 9)),
    direction=st.sampled_from(["rx", "tx"]),
    verdict=st.sampled_from(["", "ok", "crc_error", "secoc_mac"]),
)
def test_hot_path_json_is_the_record(t: float, ident: int, flags: tuple[bool, ...], data: bytes,
                                     channel: object, direction: str, verdict: str) -> None:
    from bridge.mcap_records import frame_record_json, frame_to_record

    ext, fd, brs, esi, remote, error = flags
    msg = can.Message(timestamp=t, arbitration_id=ident if ext else ident & 0x7FF,
                      is_extended_id=ext, is_fd=fd, bitrate_switch=brs,
                      error_state_indicator=esi, is_remote_frame=remote and not fd,
                      is_error_frame=error, data=data if fd else data[:8], channel=channel,
                      check=False)
    t_ns, raw = frame_record_json(msg, direction, verdict)
    rec = frame_to_record(msg, direction, verdict)
    assert json.loads(raw) == rec and t_ns == rec["t_ns"]


_JSON_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(),
              st.text(max_size=6)),
    lambda inner: st.one_of(st.lists(inner, max_size=4),
                            st.dictionaries(st.text(max_size=4), inner, max_size=4)),
    max_leaves=12)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(rec=st.dictionaries(st.text(max_size=6), _JSON_VALUES, max_size=6),
       floats=st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=30))
def test_record_json_reads_back_as_json_dumps(rec: dict, floats: list[float]) -> None:
    """orjson on the fast path, json.dumps where they would differ (NaN, inf, None)."""
    from bridge.mcap_records import record_json

    rec = {**rec, "x": floats}
    got, want = json.loads(record_json(rec)), json.loads(json.dumps(rec))

    def same(a: object, b: object) -> bool:  # NaN == NaN, -0.0 keeps its sign
        if isinstance(a, float) and isinstance(b, float):
            return (a != a and b != b) or (a == b and str(a)[0] == str(b)[0])
        if isinstance(a, list) and isinstance(b, list):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
        if isinstance(a, dict) and isinstance(b, dict):
            return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
        return type(a) is type(b) and a == b

    assert same(got, want), (got, want)
