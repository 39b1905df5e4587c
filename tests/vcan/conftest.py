"""Fixtures of the SocketCAN suite (``make test-vcan`` runs it under ``scripts/vcan-run``).

Every test here is marked ``vcan`` and skipped, with the reason, where ``/sys/class/net/vcan0``
does not exist (for example in ``make test``'s host-local namespace on a kernel without CAN).
Buses are python-can ``socketcan`` buses opened through the project's ``bridge.bus.open_bus``
(which names interface, channel, reason and fix when an open fails).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest
from vcan_helpers import VcanRun, have_iface, vcan_bench_run

from bridge.bus import open_bus as bridge_open_bus


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if have_iface("vcan0"):
        return
    mode = os.environ.get("VCAN_RUN_MODE")
    if mode and any("vcan" in item.keywords for item in items):
        # scripts/vcan-run promised a vcan0: its absence is a failure, not a quiet skip
        raise pytest.UsageError(f"scripts/vcan-run (mode {mode}) gave no /sys/class/net/vcan0")
    skip = pytest.mark.skip(reason="no SocketCAN vcan0 here: run it with make test-vcan")
    for item in items:
        if "vcan" in item.keywords:
            item.add_marker(skip)


OpenBus = Callable[..., can.BusABC]


@pytest.fixture
def open_bus() -> Iterator[OpenBus]:
    """Factory ``open_bus(channel="vcan0", **kwargs)`` of socketcan buses, all shut down after."""
    opened: list[can.BusABC] = []

    def _open(channel: str = "vcan0", **kwargs: Any) -> can.BusABC:
        if not have_iface(channel):
            pytest.skip(f"interface {channel} does not exist here")
        bus = bridge_open_bus(interface="socketcan", channel=channel, **kwargs)
        opened.append(bus)
        return bus

    yield _open
    for bus in opened:
        bus.shutdown()


@pytest.fixture(scope="session")
def vcan_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[VcanRun]:
    """The classic-profile ``bench run`` on vcan0 (:func:`vcan_helpers.vcan_bench_run`), once:
    its own test checks it, and the FD test starts from the model its campaign identified."""
    if not have_iface("vcan0"):
        pytest.skip("interface vcan0 does not exist here")
    buses = [bridge_open_bus(interface="socketcan", channel="vcan0") for _ in range(2)]
    try:
        yield vcan_bench_run(tmp_path_factory.mktemp("vcan") / "run", *buses)
    finally:
        for bus in buses:
            bus.shutdown()
