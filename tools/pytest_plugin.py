"""The bench as a pytest plugin: fixtures that put our plant on a bus for a user's ECU test.

Registered as the ``pytest11`` entry point ``suspension_bench`` (on when the package is
installed; a test that uses none of its fixtures starts nothing). Options:
``--bench-interface`` (default udp_multicast), ``--bench-channel``, ``--bench-port``,
``--bench-clock`` (``lockstep``, the default, waits for every answer: results repeat exactly on
a loaded CI host; ``realtime``).

Fixtures:

- ``bench_bus``: the bus settings (``interface``, ``channel``, ``port``, ``clock``) and
  ``ecu_args``, the same as command-line options for an ECU process;
- ``bench_plant``: a ``bench sim`` process on that bus with a rig console; its
  ``road_test(road, mode=..., speed=..., duration=..., seed=...)`` commands one road test and
  returns the metrics the plant sent (``PLANT_Result``).

A user's ECU test (the ECU under test answers on the same bus)::

    def test_my_ecu_damps_pitch(bench_plant, my_ecu):
        passive = bench_plant.road_test("bumpy", mode="passive")
        active = bench_plant.road_test("bumpy", mode="active")
        assert active["rms_thetaddot"] < 0.8 * passive["rms_thetaddot"]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("suspension-bench", "the bench's plant fixtures")
    group.addoption("--bench-interface", default="udp_multicast",
                    help="python-can interface of the bench's bus (default udp_multicast)")
    group.addoption("--bench-channel", default=None, help="channel, e.g. vcan0")
    group.addoption("--bench-port", type=int, default=None,
                    help="udp_multicast port (default: one per test process)")
    group.addoption("--bench-clock", default="lockstep", choices=("lockstep", "realtime"),
                    help="the plant's clock (default lockstep)")


@dataclass(frozen=True)
class BenchBus:
    """Where the bench's plant runs (the ``--bench-*`` options).

    Attributes
    ----------
    interface : str
        python-can interface (``udp_multicast``, ``socketcan``, ...).
    channel : str or None
        Channel (``vcan0``; None: the interface's default, the bench's group for udp).
    port : int or None
        udp_multicast port.
    clock : str
        The plant's clock: ``lockstep`` (waits for every answer) or ``realtime``.
    """

    interface: str
    channel: str | None
    port: int | None
    clock: str

    @property
    def node_args(self) -> list[str]:
        """``bench`` bus options."""
        out = ["-i", self.interface]
        if self.channel:
            out += ["-c", self.channel]
        if self.port is not None:
            out += ["--port", str(self.port)]
        return out

    @property
    def ecu_args(self) -> list[str]:
        """The same bus for ``examples/my_ecu.py`` style options (``-i``, ``-c``, ``--port``)."""
        return self.node_args


@pytest.fixture(scope="session")
def bench_bus(request: pytest.FixtureRequest) -> BenchBus:
    """The bus settings of ``--bench-*`` (a udp port of its own per test process)."""
    opt = request.config.getoption
    iface = opt("--bench-interface")
    port = opt("--bench-port")
    if port is None and iface == "udp_multicast":
        port = 47500 + os.getpid() % 1000
    return BenchBus(iface, opt("--bench-channel"), port, opt("--bench-clock"))


class BenchPlant:
    """Our plant (a ``bench sim`` process) and a rig console on ``bus``."""

    def __init__(self, bus: BenchBus, start_timeout: float = 300.0) -> None:
        from bridge.codec import Codec
        from tools.rig import WATCH, Rig
        from tools.runfiles import StopFlag, open_node_bus

        self.bus_settings, self.start_timeout = bus, start_timeout
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "sim", "--clock", bus.clock, *bus.node_args],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        args = argparse.Namespace(interface=bus.interface, channel=bus.channel, bitrate=None,
                                  fd=False, port=bus.port)
        self._codec = Codec(node="RIG")
        self._bus = open_node_bus(args, self._codec, receive_ids=WATCH)
        self.rig = Rig(self._bus, self._codec, {"plant": self.proc},
                       {"plant": Path(os.devnull)}, StopFlag(), lambda s: None)
        self._ready = False

    def road_test(self, road: str, mode: str = "active", speed: float | None = None,
                  duration: float | None = None, seed: int = 0) -> dict[str, Any]:
        """Command one road test and wait for its result.

        Parameters
        ----------
        road : str
            ``bumpy`` or ``iso-A`` .. ``iso-H``.
        mode : str
            ``active`` (the device under test drives the actuators) or ``passive`` (zero force).
        speed : float, optional
            Vehicle speed, m/s (default: the road's, 20 m/s bumpy, 10 m/s ISO).
        duration : float, optional
            Length of the test, s (default: the road's, 4.3 s bumpy, 10 s ISO).
        seed : int
            Road seed of the test (sent with the command; 0-65535).

        Returns
        -------
        dict
            The metrics the plant sent in ``PLANT_Result``: ``rms_zddot_m``, ``peak_zddot_m``
            (m/s^2), ``rms_thetaddot``, ``peak_thetaddot``, ``rms_phiddot``, ``peak_phiddot``
            (rad/s^2), ``rms_eta`` and ``peak_mu`` (lists of 4, FL FR RL RR).
        """
        from sim.roads import road_defaults
        from sim.vehicle import resolve_vehicle
        from tools.dut import result_metrics
        from tools.rig import road_test

        if not self._ready:
            self.rig.wait_for(lambda: self.rig.plant_mode is not None, self.start_timeout,
                              "the bench's plant to appear on the bus")
            self.rig.pump(0.5)
            self._ready = True
        v0, t0 = road_defaults(road)
        tid = road_test(self.rig, road, v0 if speed is None else speed,
                        t0 if duration is None else duration, seed, mode, lambda s: None)
        return result_metrics(self.rig.results[tid], resolve_vehicle(None).params)

    def close(self) -> None:
        """Stop the plant process and close the rig's bus."""
        from tools.cmd_run import stop_nodes

        stop_nodes({"plant": self.proc})
        self._bus.shutdown()


@pytest.fixture()
def bench_plant(bench_bus: BenchBus) -> Iterator[BenchPlant]:
    """A plant on ``bench_bus`` for one test, stopped after it."""
    plant = BenchPlant(bench_bus)
    try:
        yield plant
    finally:
        plant.close()
