"""The ``/events`` record: a ``foxglove.Log`` message that also carries the event's fields.

Each event (a phase change, a fault, a safety fallback, a configuration) is one JSON message in
the layout of Foxglove's published ``foxglove.Log`` schema, so Foxglove's Log panel lists it with
its level and node name, plus the bench's own fields beside the Log fields (the published schema
allows extra properties):

``timestamp`` ``{"sec", "nsec"}`` (the event time), ``level`` (1 debug, 2 info, 3 warning,
4 error, 5 fatal), ``message`` (``"kind: field=value, ..."``, subject first, ``tick`` and
``mode`` last: what the Log panel shows), ``name``
(the node: ``plant``, ``controller``), ``file`` ``""``, ``line`` ``0``; then ``kind`` (the event's
name, e.g. ``actuator_timeout``) and the event's fields (``tick``, ``actuator``, ...), each at the
top level, so tools read ``rec["kind"]`` and ``rec["actuator"]`` and Foxglove plots
``/events.tick``. A field whose name is a Log field is stored as ``event_<name>``.

Levels: the caller may give one; otherwise :func:`event_level` chooses from the kind (the
table :data:`EVENT_LEVELS`) and, for kinds not in it, error for an event with an ``error``
field, else info.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: Foxglove's ``foxglove.LogLevel`` values.
LOG_LEVELS: dict[str, int] = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "error": 4,
                              "fatal": 5}
#: The fields of ``foxglove.Log``; an event field of one of these names becomes ``event_<name>``.
LOG_FIELDS = ("timestamp", "level", "message", "name", "file", "line")

#: The level of the bench's event kinds (others: :func:`event_level`).
EVENT_LEVELS: dict[str, int] = {
    # the plant's safety reactions and bad input
    "actuator_timeout": 3, "force_limited": 3, "post_limited": 3, "e2e_error": 3,
    "auth_reject": 3, "second_talker": 3, "bad_command": 3,
    # the controller's
    "imu_timeout": 3, "imu_e2e_error": 3, "closed_loop_restart": 3,
    # injected faults (bench faults, --faults) and a node losing its bus or its peer
    "fault": 3, "bus_error": 4, "plant_gone": 4,
}

EVENT_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A bench event (phase change, fault, safety fallback, configuration) as a "
                   "Foxglove log message; the event's own fields follow the Log fields.",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object", "title": "time", "description": "event time",
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
        },
        "level": {
            "title": "foxglove.LogLevel", "description": "log level",
            "oneOf": [{"title": name.upper(), "const": value}
                      for name, value in LOG_LEVELS.items()],
        },
        "message": {"type": "string", "description": "the kind and fields, as text"},
        "name": {"type": "string", "description": "the node: plant or controller"},
        "file": {"type": "string", "description": "unused (empty)"},
        "line": {"type": "integer", "minimum": 0, "description": "unused (0)"},
        "kind": {"type": "string", "description": "the event's name, e.g. actuator_timeout"},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line", "kind"],
    "additionalProperties": True,
}


def check_level(level: int | str) -> int:
    """A ``foxglove.LogLevel`` value from a name (``"warning"``) or a number 0..5."""
    if isinstance(level, str):
        try:
            return LOG_LEVELS[level.lower()]
        except KeyError:
            raise ValueError(f"event level {level!r}: expected one of "
                             f"{', '.join(LOG_LEVELS)}") from None
    if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level <= 5:
        raise ValueError(f"event level {level!r}: expected 0..5 or a level name")
    return level


def event_level(kind: str, fields: Mapping[str, Any]) -> int:
    """The level of an event that was given none (the module docstring)."""
    level = EVENT_LEVELS.get(kind)
    if level is not None:
        return level
    return LOG_LEVELS["error"] if "error" in fields else LOG_LEVELS["info"]


_LAST = ("tick", "mode")  # the text names the subject first


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return str(value)


def event_record(kind: str, t_ns: int, fields: Mapping[str, Any], node: str = "",
                 level: int | str | None = None) -> dict[str, Any]:
    """The ``/events`` JSON object of one event (the module docstring).

    Parameters
    ----------
    kind : str
        The event's name.
    t_ns : int
        Event time [ns since the epoch].
    fields : mapping
        The event's JSON-able fields.
    node : str
        The node that logs it (the Log ``name``).
    level : int, str or None
        ``foxglove.LogLevel`` (number or name); None: :func:`event_level`.
    """
    lvl = event_level(kind, fields) if level is None else check_level(level)
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    order = [k for k in fields if k not in _LAST] + [k for k in _LAST if k in fields]
    text = kind if not fields else kind + ": " + ", ".join(
        f"{k}={_text(fields[k])}" for k in order)
    rec: dict[str, Any] = {"timestamp": {"sec": max(sec, 0), "nsec": nsec if sec >= 0 else 0},
                           "level": lvl, "message": text, "name": node, "file": "", "line": 0,
                           "kind": kind}
    for k, v in fields.items():
        rec[f"event_{k}" if k in LOG_FIELDS or k == "kind" else k] = v
    return rec
