"""The benchmarks' rig: join the bus, wait for the controller's closed loop, start a road test."""

from __future__ import annotations

import time
from typing import Any


def command_road_test(codec: Any, port: int, duration: float, wait_ready: bool = True,
                      wait_s: float = 60.0) -> None:
    """Join the udp bus on ``port``, (wait for the closed loop,) command one ISO C road test.

    One ``codec`` for every command of a run: its E2E counter must move on (a fresh codec would
    repeat counter 0 and the plant would drop the command as a repeated frame). The rig leaves
    the bus at once, so no third receiver loads it during the measurement.
    """
    from bridge.bus import NodeBus, open_bus
    from bridge.protocol import BenchCommand, ControllerMode, FrameId, Phase, RoadId

    bus = NodeBus.for_node(open_bus("udp_multicast", port=port), codec)
    try:
        end = time.monotonic() + wait_s
        while wait_ready and time.monotonic() < end:
            msg = bus.recv(0.1)
            if msg is not None and msg.arbitration_id == FrameId.CTRL_Status:
                d = codec.decode(msg)
                if d.valid and d.signals["Phase"] == Phase.closed_loop:
                    break
        bus.send(codec.encode("BENCH_Command", {
            "Command": BenchCommand.start_road_test, "RoadId": RoadId.iso_C, "Speed": 10.0,
            "Duration": duration, "Seed": 0, "ControllerMode": ControllerMode.active}))
    finally:
        bus.shutdown()
