"""Checks of an MCAP file against Foxglove's published schemas (from the foxglove-sdk package),
and a minimal Foxglove WebSocket client for the live-view tests."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from pathlib import Path
from typing import Any

import jsonschema
from mcap.reader import make_reader

from bridge.logs import read_mcap_tolerant

_JSON_OF_PROTO = {9: str, 7: int, 13: int, 5: int, 3: int, 1: float, 2: float, 8: bool}


def foxglove_log_fields() -> tuple[dict[str, Any], set[int]]:
    """The fields of ``foxglove.Log`` from the SDK's published descriptor: ``{name: field}``
    and the values of its ``Level`` enum."""
    from foxglove.messages import Log
    from google.protobuf import descriptor_pb2

    schema = Log.get_schema()
    assert schema.name == "foxglove.Log"
    fds = descriptor_pb2.FileDescriptorSet.FromString(bytes(schema.data))
    msg = next(m for f in fds.file if f.package == "foxglove" for m in f.message_type
               if m.name == "Log")
    levels = {v.number for e in msg.enum_type if e.name == "Level" for v in e.value}
    return {f.name: f for f in msg.field}, levels


def check_foxglove_log(rec: dict[str, Any]) -> None:
    """Assert that one JSON message is a ``foxglove.Log`` as the SDK publishes it (JSON mapping:
    ``time`` as ``{sec, nsec}``, enums as numbers) and that the SDK's own ``Log`` takes it."""
    from foxglove.messages import Log, LogLevel, Timestamp

    fields, levels = foxglove_log_fields()
    for name, f in fields.items():
        assert name in rec, f"foxglove.Log field {name} missing in {rec}"
        value = rec[name]
        if f.type_name == ".google.protobuf.Timestamp":
            assert isinstance(value, dict) and set(value) == {"sec", "nsec"}, value
            assert isinstance(value["sec"], int) and value["sec"] >= 0
            assert isinstance(value["nsec"], int) and 0 <= value["nsec"] < 10**9
        elif f.type == 14:  # enum
            assert value in levels, value
        else:
            assert isinstance(value, _JSON_OF_PROTO[f.type]), (name, value)
            if f.type in (7, 13):  # fixed32 / uint32
                assert value >= 0
    names = ("Unknown", "Debug", "Info", "Warning", "Error", "Fatal")
    level = next(getattr(LogLevel, n) for n in names
                 if getattr(LogLevel, n).value == rec["level"])
    Log(timestamp=Timestamp(sec=rec["timestamp"]["sec"], nsec=rec["timestamp"]["nsec"]),
        level=level, message=rec["message"], name=rec["name"],
        file=rec["file"], line=rec["line"]).encode()


def read_mcap(path: Path, topics: list[str] | None = None,
              per_topic: int | None = None) -> dict[str, Any]:
    """Topics -> (schema name, schema dict, [message dicts]) and the attachments by name.

    ``topics``: only these (all by default). ``per_topic``: keep about this many messages of
    each topic, evenly spread over it, first and last included (the file's statistics give
    the counts); all by default. Messages come in file order, per topic in the order written
    (the project's streaming scan: the mcap reader's indexed, log-time-merged read takes twice
    as long)."""
    with path.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, path
        fh.seek(0)
        attachments = {a.name: a for a in make_reader(fh).iter_attachments()}
    counts = {summary.channels[cid].topic: n
              for cid, n in summary.statistics.channel_message_counts.items()}
    out: dict[str, Any] = {}
    for ch in summary.channels.values():
        if topics is None or ch.topic in topics:
            sch = summary.schemas[ch.schema_id]
            out[ch.topic] = (sch.name, json.loads(sch.data), [])
    stride = {t: 1 if per_topic is None else max(1, -(-counts[t] // per_topic)) for t in out}
    seen = dict.fromkeys(out, -1)
    for topic, _, data in read_mcap_tolerant(path):
        if topic in out:
            i = seen[topic] = seen[topic] + 1
            if i % stride[topic] == 0 or i == counts[topic] - 1:
                out[topic][2].append(json.loads(data))
    return {"topics": out, "attachments": attachments}


def check_file_schemas(topics: dict[str, Any]) -> None:
    """Every message given validates against its channel's JSON schema; ``/events`` is
    ``foxglove.Log``."""
    for topic, (_, schema, messages) in topics.items():
        validator = jsonschema.Draft202012Validator(schema)
        for m in messages:
            errors = list(validator.iter_errors(m))
            assert not errors, f"{topic}: {errors[0].message}"
    name, _, events = topics["/events"]
    assert name == "foxglove.Log"
    assert events
    for e in events:
        check_foxglove_log(e)


async def _receive(port: int, topics: set[str], need: int, timeout: float) -> dict[str, list]:
    import websockets

    got: dict[str, list[Any]] = {t: [] for t in topics}
    end = time.monotonic() + timeout
    async with websockets.connect(f"ws://127.0.0.1:{port}",
                                  subprotocols=["foxglove.sdk.v1"]) as ws:
        by_sub: dict[int, str] = {}
        while time.monotonic() < end and not all(len(v) >= need for v in got.values()):
            try:
                raw = await asyncio.wait_for(ws.recv(), max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(raw, str):
                op = json.loads(raw)
                if op["op"] == "advertise":
                    subs = [{"id": c["id"], "channelId": c["id"]} for c in op["channels"]
                            if c["topic"] in topics and c["id"] not in by_sub]
                    for c in op["channels"]:
                        if c["topic"] in topics:
                            by_sub[c["id"]] = c["topic"]
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif raw[0] == 1:  # messageData: opcode, subscription id, log time, payload
                sub, t_ns = struct.unpack_from("<IQ", raw, 1)
                got[by_sub[sub]].append((t_ns, json.loads(raw[13:])))
    return got


def receive_live(port: int, topics: set[str], need: int = 3, timeout: float = 20.0,
                 connect_s: float = 60.0
                 ) -> dict[str, list[tuple[int, Any]]]:
    """Connect to a Foxglove WebSocket server on 127.0.0.1, subscribe to ``topics`` and collect
    ``(log_time_ns, decoded JSON)`` until each has ``need`` messages or ``timeout`` s pass
    (the server may still be starting: connecting is retried for ``connect_s``)."""
    end = time.monotonic() + connect_s
    while True:
        try:
            return asyncio.run(_receive(port, topics, need, timeout))
        except OSError:  # refused: not listening yet
            if time.monotonic() > end:
                raise
            time.sleep(0.2)
