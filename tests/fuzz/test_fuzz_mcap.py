"""Fuzz the MCAP readers past the container: valid MCAP files whose ``/can/frames`` records are
hostile (mutated field values and types, missing keys, not JSON, not UTF-8).

Byte mutations of a real MCAP (``test_fuzz_readers.py``) mostly stop at the chunk CRC, so they
seldom reach :func:`bridge.mcap_records.record_to_frame`. Here the container is written whole
by the ``mcap`` package and only the record payloads are generated. Targets, each counted:

* ``bridge.logs.iter_frames`` (``mcap.records``): tolerant mode raises nothing, strict mode only
  ``ValueError``, and every frame it yields is well formed (types and ranges a decoder relies on).
* ``bridge.logs.read_mcap_tolerant`` (``mcap.tolerant``): raises nothing.
* ``bridge.mcap_io.McapCanReader`` (``mcap.plugin``, python-can's ``can.LogReader``): only
  ``ValueError``, well-formed frames.
"""

from __future__ import annotations

import atexit
import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import can
import fuzzkit
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

logs = pytest.importorskip("bridge.logs", reason="bridge/logs.py is not there yet")
mcap_records = pytest.importorskip("bridge.mcap_records",
                                   reason="bridge/mcap_records.py is not there yet")
mcap_io = pytest.importorskip("bridge.mcap_io", reason="bridge/mcap_io.py is not there yet")
from mcap.writer import CompressionType, Writer  # noqa: E402 (after the skips)

_WORK = Path(tempfile.mkdtemp(prefix="fuzz-mcap-"))
atexit.register(shutil.rmtree, _WORK, ignore_errors=True)

BASE = mcap_records.frame_to_record(
    can.Message(timestamp=12.5, arbitration_id=0x18, is_extended_id=False,
                data=bytes(range(8)), channel="vcan0"), "rx", "OK")
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=12)
    | st.sampled_from(["", "zz", "0", "00" * 65, "rx", "tx", "0x18", "nan"]),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
    max_leaves=4,
)


@st.composite
def records(draw: Any) -> bytes:
    """One ``/can/frames`` payload: a valid record with 0..4 fields changed, or junk bytes."""
    kind = draw(st.integers(0, 9))
    if kind == 0:
        return draw(st.binary(max_size=64))  # not JSON (or not UTF-8)
    if kind == 1:
        return json.dumps(draw(JSON_VALUES)).encode()  # JSON, but maybe not an object
    rec = dict(BASE)
    for _ in range(draw(st.integers(0, 4))):
        key = draw(st.sampled_from([*BASE, "extra"]))
        if draw(st.integers(0, 4)) == 0:
            rec.pop(key, None)
        else:
            rec[key] = draw(JSON_VALUES)
    return json.dumps(rec).encode()


def _write(path: Path, payloads: list[bytes], compression: CompressionType) -> None:
    with path.open("wb") as f:
        w = Writer(f, chunk_size=512, compression=compression)
        w.start(profile=mcap_records.PROFILE, library="fuzz")
        sid = w.register_schema(name="suspension_bench.CanFrame", encoding="jsonschema",
                                data=json.dumps(mcap_records.FRAME_SCHEMA).encode())
        ch = w.register_channel(topic=mcap_records.FRAMES_TOPIC, message_encoding="json",
                                schema_id=sid)
        for i, data in enumerate(payloads):
            w.add_message(channel_id=ch, log_time=i, publish_time=i, data=data)
        w.finish()


def assert_well_formed(msg: can.Message) -> None:
    """What a consumer of a reader (the codec, a writer, replay) relies on."""
    assert isinstance(msg.arbitration_id, int) and not isinstance(msg.arbitration_id, bool)
    assert 0 <= msg.arbitration_id <= 0x1FFFFFFF
    assert isinstance(msg.timestamp, float) and math.isfinite(msg.timestamp)
    assert isinstance(msg.data, bytearray | bytes) and len(msg.data) <= 64
    assert isinstance(msg.dlc, int) and 0 <= msg.dlc <= 64
    for flag in (msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.is_fd,
                 msg.bitrate_switch, msg.error_state_indicator, msg.is_rx):
        assert isinstance(flag, bool)
    assert msg.channel is None or isinstance(msg.channel, str | int)


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD],
                         ids=["none", "zstd"])
def test_mcap_records_never_crash_the_readers(compression: CompressionType) -> None:
    # four reads an example: half the slice in make test, the full share in the campaign
    @settings(fuzzkit.FUZZ, max_examples=fuzzkit.EXAMPLES if fuzzkit.LONG
              else max(1, fuzzkit.EXAMPLES // 2))
    @given(st.lists(records(), min_size=1, max_size=6))
    def run(payloads: list[bytes]) -> None:
        p = _WORK / "case.mcap"
        _write(p, payloads, compression)
        blob = b"".join(payloads)

        fuzzkit.note_input("mcap.records")
        rep = logs.LogReadReport(str(p), ".mcap")
        try:
            frames = list(logs.iter_frames(p, tolerant=True, report=rep))
        except Exception as exc:
            fuzzkit.note_escape("mcap.records tolerant", exc, blob)
            raise
        for m in frames:
            assert_well_formed(m)
        assert rep.frames == len(frames) and (rep.complete or rep.error)
        try:
            strict = list(logs.iter_frames(p))
        except ValueError as exc:
            assert not rep.complete and str(exc)
        except Exception as exc:
            fuzzkit.note_escape("mcap.records strict", exc, blob)
            raise
        else:
            assert rep.complete and len(strict) == len(frames)

        fuzzkit.note_input("mcap.tolerant")
        try:
            n = sum(1 for _ in logs.read_mcap_tolerant(p))
        except Exception as exc:
            fuzzkit.note_escape("mcap.tolerant", exc, blob)
            raise
        assert n == len(payloads)

        fuzzkit.note_input("mcap.plugin")
        try:
            with can.LogReader(str(p)) as reader:
                got = list(reader)
        except ValueError:
            got = []
        except Exception as exc:
            fuzzkit.note_escape("mcap.plugin", exc, blob)
            raise
        for m in got:
            assert_well_formed(m)

    run()


CRASHES = Path(__file__).resolve().parent / "crashes"


@pytest.mark.parametrize("name", ["mcap-record-null-typeerror.mcap",
                                  "mcap-record-id-null-yields-bad-frame.mcap"])
def test_bad_frame_record_stops_the_read_with_a_valueerror(name: str) -> None:
    # found by this harness: a JSON ``null`` record leaked TypeError from can.LogReader, and a
    # record with ``"id": null`` came out of bridge.logs as a frame with arbitration_id None
    p = CRASHES / name
    frames, rep = logs.read_frames(p, tolerant=True)
    assert len(frames) == 1 and not rep.complete
    assert rep.error is not None and "frame record" in rep.error
    assert rep.stopped_at is not None and rep.stopped_at > 0
    assert_well_formed(frames[0])
    with pytest.raises(ValueError, match="frame record"):
        logs.read_frames(p)
    with pytest.raises(ValueError, match="frame record"), can.LogReader(str(p)) as reader:
        list(reader)
