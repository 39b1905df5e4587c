"""A user's ECU test with the bench's pytest plugin: our plant on the bus, the ECU answering.

``pytest examples/test_my_ecu.py [--bench-interface socketcan --bench-channel vcan0]``
"""

import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture()
def my_ecu(bench_bus):
    ecu = subprocess.Popen([sys.executable, Path(__file__).with_name("my_ecu.py"),
                            *bench_bus.ecu_args])
    yield ecu
    ecu.terminate()
    ecu.wait(30)


def test_my_ecu_damps_pitch_and_roll(bench_plant, my_ecu):
    passive = bench_plant.road_test("bumpy", mode="passive")
    active = bench_plant.road_test("bumpy", mode="active")
    assert active["rms_thetaddot"] < 0.8 * passive["rms_thetaddot"]
    assert active["rms_phiddot"] < 0.8 * passive["rms_phiddot"]
    assert max(active["peak_mu"]) < 1.0
