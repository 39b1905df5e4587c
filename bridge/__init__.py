"""The CAN bridge: DBC codec with E2E, buses, clocks, MCAP logging, log readers, faults.

Exported: the exception root :class:`BenchError` and the protocol constants of
:mod:`bridge.protocol` (``FrameId``, ``Phase``, ``PlantMode``, ``BenchCommand``,
``ControllerMode``, ``RoadId``; loaded with the DBC on first use).
"""

from __future__ import annotations

from typing import Any

from bridge.errors import BenchError, BridgeError, BusOpenError

_PROTOCOL = ("FrameId", "Phase", "PlantMode", "BenchCommand", "ControllerMode", "ActuatorMode",
             "RoadId", "ACT", "POST", "CORNERS", "ROAD_NAMES")
__all__ = ["BenchError", "BridgeError", "BusOpenError", *_PROTOCOL]


def __getattr__(name: str) -> Any:
    if name in _PROTOCOL:
        from bridge import protocol

        return getattr(protocol, name)
    raise AttributeError(f"module 'bridge' has no attribute {name!r}")
