"""The ``--faults`` spec of :mod:`bridge.faults`: syntax, parsing and checks (:class:`FaultSpec`).

Spec syntax: :data:`SYNTAX` and the table in ``docs/faults.md``. Every bad key or value is a
``ValueError`` that names it and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import can

SYNTAX = (
    "comma-separated key=value: drop|dup|corrupt|stale|dlc|unknown|reorder=P (0..1 or N%), "
    "delay|jitter|hold|fail=D (e.g. 2ms, 500us, 0.1s), burst=L@T (e.g. 50ms@1s), "
    "ids=A-B|C (e.g. 0x100-0x10F|0x18), direction=tx|rx|both, seed=N, unknown_id=0x7FF"
)
RATE_KINDS = ("drop", "dup", "corrupt", "stale", "dlc", "unknown", "reorder")
#: Every counter in :attr:`FaultyBus.stats`.
STAT_KINDS = (
    "frames", "unaffected", "delivered", "burst", "delay", "discarded", "fail", *RATE_KINDS,
)
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
_UNITS = {"us": 1e-6, "ms": 1e-3, "s": 1.0}


def _bad(key: str, value: str, expected: str) -> ValueError:
    return ValueError(f"fault spec: bad {key}={value!r}: expected {expected}; syntax: {SYNTAX}")


def _prob(key: str, text: str) -> float:
    try:
        p = float(text[:-1]) / 100.0 if text.endswith("%") else float(text)
    except ValueError:
        raise _bad(key, text, "a probability in [0, 1] or a percentage") from None
    if not 0.0 <= p <= 1.0:
        raise _bad(key, text, "a probability in [0, 1] or a percentage")
    return p


def _duration(key: str, text: str) -> float:
    for unit in ("us", "ms", "s"):
        if text.endswith(unit):
            try:
                d = float(text[: -len(unit)]) * _UNITS[unit]
            except ValueError:
                break
            if d < 0.0 or d != d:
                break
            return d
    raise _bad(key, text, "a duration >= 0 with a unit us, ms or s (e.g. 2ms)")


def _int(key: str, text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise _bad(key, text, "an integer (decimal or 0x hex)") from None


def _ids(text: str) -> tuple[tuple[int, int], ...]:
    out = []
    for part in text.split("|"):
        lo, _, hi = part.partition("-")
        a, b = _int("ids", lo.strip()), _int("ids", (hi or lo).strip())
        if not 0 <= a <= b <= 0x1FFFFFFF:
            raise _bad("ids", text, "ranges A-B with 0 <= A <= B <= 0x1FFFFFFF")
        out.append((a, b))
    return tuple(out)


@dataclass(frozen=True)
class FaultSpec:
    """What to inject (rates are per affected frame, durations in s). See the module table."""

    drop: float = 0.0
    dup: float = 0.0
    corrupt: float = 0.0
    stale: float = 0.0
    dlc: float = 0.0
    unknown: float = 0.0
    reorder: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    hold: float = 0.020
    fail: float = 0.0  # > 0: the bus is gone that long after opening (every call raises)
    burst: tuple[float, float] | None = None
    ids: tuple[tuple[int, int], ...] | None = None
    direction: str = "both"
    seed: int = 0
    unknown_id: int = 0x7FF

    @classmethod
    def parse(cls, text: str) -> FaultSpec:
        """Parse ``"drop=0.05,delay=2ms,burst=50ms@1s,seed=3"``; ``ValueError`` naming the bad
        key or value and the accepted syntax."""
        values: dict[str, Any] = {}
        for item in (s.strip() for s in text.split(",")):
            if not item:
                continue
            key, eq, value = item.partition("=")
            key, value = key.strip().lower(), value.strip()
            if not eq or not value:
                raise ValueError(f"fault spec: {item!r} is not key=value; syntax: {SYNTAX}")
            if key in values:
                raise ValueError(f"fault spec: {key} given twice; syntax: {SYNTAX}")
            if key in RATE_KINDS:
                values[key] = _prob(key, value)
            elif key in ("delay", "jitter", "hold", "fail"):
                values[key] = _duration(key, value)
            elif key == "burst":
                length, at, period = value.partition("@")
                if not at:
                    raise _bad(key, value, "LENGTH@PERIOD (e.g. 50ms@1s)")
                lp = (_duration(key, length), _duration(key, period))
                if not 0.0 < lp[0] < lp[1]:
                    raise _bad(key, value, "0 < LENGTH < PERIOD")
                values[key] = lp
            elif key == "ids":
                values[key] = _ids(value)
            elif key == "direction":
                if value not in ("tx", "rx", "both"):
                    raise _bad(key, value, "tx, rx or both")
                values[key] = value
            elif key in ("seed", "unknown_id"):
                values[key] = _int(key, value)
                if key == "unknown_id" and not 0 <= values[key] <= 0x1FFFFFFF:
                    raise _bad(key, value, "a CAN ID in [0, 0x1FFFFFFF]")
            else:
                raise ValueError(f"fault spec: unknown key {key!r}; syntax: {SYNTAX}")
        return cls(**values)

    def __str__(self) -> str:
        parts = []
        for f in fields(self):
            v = getattr(self, f.name)
            if v == f.default:
                continue
            if f.name in ("delay", "jitter", "hold", "fail"):
                parts.append(f"{f.name}={v * 1e3:g}ms")
            elif f.name == "burst":
                parts.append(f"burst={v[0] * 1e3:g}ms@{v[1] * 1e3:g}ms")
            elif f.name == "ids":
                parts.append("ids=" + "|".join(f"{a:#x}-{b:#x}" for a, b in v))
            elif f.name == "unknown_id":
                parts.append(f"unknown_id={v:#x}")
            else:
                parts.append(f"{f.name}={v:g}" if isinstance(v, float) else f"{f.name}={v}")
        return ",".join(parts)

    def affects(self, msg: can.Message, direction: str) -> bool:
        """True when ``msg`` going ``direction`` (``"tx"``/``"rx"``) is subject to faults."""
        if self.direction not in ("both", direction):
            return False
        if self.ids is None:
            return True
        return any(a <= msg.arbitration_id <= b for a, b in self.ids)
