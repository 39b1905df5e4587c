"""The record layout of the bench's MCAP files: topics, JSON schemas, CAN frame records.

The topics and fields are documented in docs/bridge-logging.md; these functions are shared by
the writer (:class:`bridge.mcap_log.McapLogger`) and the readers (:mod:`bridge.mcap_io`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import can
import orjson

FRAMES_TOPIC = "/can/frames"
DECODED_PREFIX = "/can/decoded/"
EVENTS_TOPIC = "/events"
PROFILE = "suspension-bench"


FRAME_SCHEMA: dict[str, Any] = {
    "title": "suspension_bench.CanFrame",
    "description": "One CAN / CAN FD frame as python-can sees it; data is lower-case hex.",
    "type": "object",
    "properties": {
        "t_ns": {"type": "integer", "description": "frame time [ns], equal to log_time"},
        "id": {"type": "integer", "description": "arbitration id"},
        "extended": {"type": "boolean"},
        "fd": {"type": "boolean"},
        "brs": {"type": "boolean", "description": "bit rate switch (FD)"},
        "esi": {"type": "boolean", "description": "error state indicator (FD)"},
        "remote": {"type": "boolean"},
        "error": {"type": "boolean"},
        "dlc": {"type": "integer"},
        "data": {"type": "string", "description": "payload, lower-case hex, 2 digits a byte"},
        "channel": {"type": ["integer", "string", "null"]},
        "direction": {"type": "string", "enum": ["rx", "tx"]},
        "e2e": {"type": "string", "description": "E2E verdict, when checked"},
    },
    "required": ["t_ns", "id", "extended", "fd", "remote", "error", "dlc", "data", "direction"],
}

def seconds_to_ns(t: float) -> int:
    """Convert a python-can timestamp [s] to integer nanoseconds, exact to 0.5 ns.

    The integer part is split off first so that large epoch times keep their sub-us digits
    (``t * 1e9`` alone rounds to 256 ns near 1.7e9 s).
    """
    whole = int(t // 1)
    return whole * 1_000_000_000 + round((t - whole) * 1e9)


def frame_to_record(msg: can.Message, direction: str, verdict: str = "") -> dict[str, Any]:
    """The ``/can/frames`` JSON record of ``msg`` (see the module docstring)."""
    rec: dict[str, Any] = {
        "t_ns": seconds_to_ns(msg.timestamp),
        "id": msg.arbitration_id,
        "extended": msg.is_extended_id,
        "fd": msg.is_fd,
        "brs": msg.bitrate_switch,
        "esi": msg.error_state_indicator,
        "remote": msg.is_remote_frame,
        "error": msg.is_error_frame,
        "dlc": msg.dlc,
        "data": bytes(msg.data).hex(),
        "channel": msg.channel,
        "direction": direction,
    }
    if verdict:
        rec["e2e"] = verdict
    return rec


_JSON_CACHE: dict[Any, str] = {}


def _json_atom(value: Any) -> str:
    """``json.dumps(value)`` of a channel, direction or verdict, cached (a handful of values)."""
    key = (type(value), value)
    try:
        text = _JSON_CACHE.get(key)
    except TypeError:  # an unhashable channel
        return json.dumps(value)
    if text is None:
        text = json.dumps(value)
        if len(_JSON_CACHE) < 4096:
            _JSON_CACHE[key] = text
    return text


def frame_record_json(msg: can.Message, direction: str, verdict: str = "") -> tuple[int, bytes]:
    """``(t_ns, JSON bytes)`` of the :func:`frame_to_record` record, formatted directly.

    The logging hot path: the same JSON object as ``json.dumps(frame_to_record(...))`` without
    building the dict or calling ``json.dumps`` (see :func:`frame_json`).
    """
    return frame_json(msg.timestamp, msg.arbitration_id, msg.is_extended_id, msg.is_fd,
                      msg.bitrate_switch, msg.error_state_indicator, msg.is_remote_frame,
                      msg.is_error_frame, msg.dlc, bytes(msg.data), msg.channel, direction,
                      verdict)


_PARTS: dict[tuple[Any, ...], tuple[str, str]] = {}
_B = ("true", "false")


def _parts(ext: Any, fd: Any, brs: Any, esi: Any, remote: Any, error: Any, channel: Any,
           direction: str, verdict: str | None) -> tuple[str, str]:
    """The fixed text around ``dlc`` and ``data`` of a frame record with these fields."""
    mid = (f',"extended":{_B[not ext]},"fd":{_B[not fd]},"brs":{_B[not brs]},'
           f'"esi":{_B[not esi]},"remote":{_B[not remote]},"error":{_B[not error]},"dlc":')
    tail = f'","channel":{_json_atom(channel)},"direction":{_json_atom(direction)}'
    if verdict:
        tail += f',"e2e":{_json_atom(verdict)}'
    return mid, tail + "}"


def frame_json(t: float, ident: int, ext: Any, fd: Any, brs: Any, esi: Any, remote: Any,
               error: Any, dlc: int, data: bytes, channel: Any, direction: str,
               verdict: str | None = "") -> tuple[int, bytes]:
    """``(t_ns, JSON bytes)`` of a frame record from the frame's fields (``t`` in s).

    The writer process's hot path: the text around ``dlc`` and ``data`` depends only on the
    flags, channel, direction and verdict, which a bench repeats for every frame, so it is
    made once per combination (at most 4,096 kept) and the frame costs one f-string.
    """
    t_ns = seconds_to_ns(t)
    key = (ext, fd, brs, esi, remote, error, type(channel), channel, direction, verdict)
    try:
        parts = _PARTS.get(key)
        cache = True
    except TypeError:  # an unhashable channel
        parts, cache = None, False
    if parts is None:
        parts = _parts(ext, fd, brs, esi, remote, error, channel, direction, verdict)
        if cache and len(_PARTS) < 4096:
            _PARTS[key] = parts
    mid, tail = parts
    return t_ns, (f'{{"t_ns":{t_ns},"id":{int(ident)}{mid}{int(dlc)},"data":"{data.hex()}'
                  f'{tail}').encode()


def record_to_frame(rec: Mapping[str, Any]) -> can.Message:
    """Rebuild the :class:`can.Message` of a ``/can/frames`` record (inverse of
    :func:`frame_to_record`; the timestamp is ``t_ns / 1e9``, correctly rounded)."""
    return can.Message(
        timestamp=rec["t_ns"] / 1_000_000_000,
        arbitration_id=rec["id"],
        is_extended_id=rec["extended"],
        is_remote_frame=rec["remote"],
        is_error_frame=rec["error"],
        is_fd=rec["fd"],
        bitrate_switch=rec.get("brs", False),
        error_state_indicator=rec.get("esi", False),
        dlc=rec["dlc"],
        data=bytes.fromhex(rec["data"]),
        channel=rec.get("channel"),
        is_rx=rec["direction"] == "rx",
        check=False,
    )


#: Largest ``id`` of a frame record: 32 bits, for python-can error frames that keep
#: SocketCAN's flag bits in the id (``0x20000080``); data frames use 29 bits at most.
MAX_RECORD_ID = 0xFFFFFFFF
#: Largest ``dlc`` of a frame record: one byte, as BLF and SocketCAN store it (python-can's
#: BLF reader gives error frames a dlc of up to 255); data bytes are at most 64.
MAX_RECORD_DLC = 0xFF
MAX_RECORD_DATA = 64


def check_frame_record(rec: Mapping[str, Any]) -> None:
    """Check the ranges of a ``/can/frames`` record whose fields have the right JSON types.

    Accepts everything :func:`frame_to_record` makes from a frame python-can can hold in any
    of its log formats, so a record the writer took always reads back.

    Raises
    ------
    ValueError
        A field out of range, naming it and the range expected.
    """
    if not 0 <= rec["id"] <= MAX_RECORD_ID:
        raise ValueError(f"frame record id {rec['id']}: expected 0..0x{MAX_RECORD_ID:X}")
    if not 0 <= rec["dlc"] <= MAX_RECORD_DLC:
        raise ValueError(f"frame record dlc {rec['dlc']}: expected 0..{MAX_RECORD_DLC}")
    if rec["direction"] not in ("rx", "tx"):
        raise ValueError(f"frame record direction {rec['direction']!r:.20}: expected rx or tx")
    if len(rec["data"]) > 2 * MAX_RECORD_DATA:
        raise ValueError(f"frame record data of {len(rec['data']) // 2} bytes: expected <= "
                         f"{MAX_RECORD_DATA}")
    if abs(rec["t_ns"]) >= 2**63:
        raise ValueError(f"frame record t_ns {rec['t_ns']}: expected a 64-bit time [ns]")
    bytes.fromhex(rec["data"])  # ValueError on bad hex


def _describe_signal(sig: Any) -> str:
    parts = []
    if sig.unit:
        parts.append(f"unit {sig.unit}")
    if sig.minimum is not None or sig.maximum is not None:
        parts.append(f"range [{sig.minimum}, {sig.maximum}]")
    if sig.comment:
        parts.append(str(sig.comment))
    return "; ".join(parts) or sig.name


def dbc_message_schema(message: Any) -> dict[str, Any]:
    """JSON schema of ``/can/decoded/<name>`` for a cantools ``Message``: one number a signal,
    with unit and min/max in each field's description."""
    return {
        "title": f"suspension_bench.decoded.{message.name}",
        "description": f"{message.name} (0x{message.frame_id:X}) decoded through the DBC",
        "type": "object",
        "properties": {
            s.name: {"type": "number", "description": _describe_signal(s)} for s in message.signals
        },
    }


def _numeric_schema(title: str, fields: Mapping[str, Any]) -> dict[str, Any]:
    props: dict[str, Any] = {}
    for name, value in fields.items():
        if isinstance(value, list | tuple):
            props[name] = {"type": "array", "items": {"type": "number"}}
        else:
            props[name] = {"type": "number"}
    return {"title": title, "type": "object", "properties": props}


_ORJSON_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS


def record_json(rec: Mapping[str, Any]) -> bytes:
    """Compact JSON of a record: orjson (~20x ``json.dumps`` on a truth record's 30 floats),
    ``json.dumps`` where orjson differs: a value it cannot encode, or a NaN/inf (orjson writes
    ``null``; ``json.dumps`` writes ``NaN``, which Python's readers give back as a float)."""
    try:
        data = orjson.dumps(rec, option=_ORJSON_OPTIONS)
    except TypeError:  # orjson.JSONEncodeError
        data = b"null"
    if b"null" in data:
        return json.dumps(rec, separators=(",", ":")).encode()
    return data
