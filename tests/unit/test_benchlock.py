"""One bench per bus and per folder (tools.benchlock) and the rig's bounded result wait
(tools.rigwait), on python-can's in-process ``virtual`` bus."""

from __future__ import annotations

import time
from pathlib import Path
from types import SimpleNamespace

import can
import pytest

from bridge.codec import Codec
from tools.benchlock import lock_bus, lock_folder, probe_bus, probe_ids, release_locks
from tools.errors import BenchError
from tools.rigwait import RESULT_SIGNALS, ResultWait


def test_probe_hears_a_plant_and_passes_a_quiet_bus() -> None:
    channel = f"probe-{time.monotonic_ns()}"
    rig = can.Bus(interface="virtual", channel=channel)
    plant = can.Bus(interface="virtual", channel=channel)
    try:
        probe_bus(rig, "quiet", seconds=0.2)  # nothing on it: passes
        status = Codec(node="PLANT").encode("PLANT_Status", {
            "Mode": 0, "FaultFlags": 0, "DeadlineMisses": 0, "Tick": 5, "SimTime": 0.01})
        plant.send(status)
        with pytest.raises(BenchError, match=r"another bench is running on it .*1 PLANT_Status"):
            probe_bus(rig, "busy", seconds=0.2)
    finally:
        rig.shutdown()
        plant.shutdown()
    assert probe_ids()["PLANT_Status"] == status.arbitration_id


def test_a_locked_folder_or_bus_is_refused_until_released(tmp_path: Path) -> None:
    info = {"interface": "virtual", "channel": str(tmp_path)}
    try:
        lock_folder(tmp_path)
        lock_bus(info, tmp_path)
        with pytest.raises(BenchError, match="another bench run is writing there"):
            lock_folder(tmp_path)
        with pytest.raises(BenchError, match=r"another bench run uses it on this host \(pid"):
            lock_bus(info)
    finally:
        release_locks()
    lock_folder(tmp_path)  # free again
    lock_bus(info)
    release_locks()


def test_result_wait_is_bounded_once_the_plant_finished() -> None:
    rig = SimpleNamespace(results={}, plant_mode=0)
    wait = ResultWait(rig, set(), "the bumpy active test", wait_s=0.05)
    assert not wait()  # idle before the road test: not a reason to give up
    time.sleep(0.1)
    assert not wait()
    rig.plant_mode = 2
    assert not wait()
    rig.plant_mode = 0
    rig.results[1] = {f"s{i}": 0.0 for i in range(5)}
    assert not wait()
    time.sleep(0.1)
    with pytest.raises(BenchError, match="finished the bumpy active test but 5 of 14"):
        wait()
    rig.results[1] = {f"s{i}": 0.0 for i in range(RESULT_SIGNALS)}
    assert wait()
