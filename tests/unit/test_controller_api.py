"""The public controller and plant API: protocols, the registry, loading a user's class."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from controller import Command, Controller, ControllerSetup, LqgController, Passive, as_command
from sim import Plant, PlantModel
from sim.vehicle import resolve_vehicle
from tools.controllers import CONTROLLERS, ENTRY_POINT_GROUP, factory, make_controller, registered
from tools.errors import BenchError

ROOT = Path(__file__).resolve().parents[2]
USER_MODULE = """
import numpy as np

class Gain:
    def __init__(self, setup):
        self.gain = float(setup.options.get("gain", 2.0))
        self.sequences = []

    def new_sequence(self, kind):
        self.sequences.append(kind)

    def on_sample(self, k, imu):
        return np.full(4, self.gain * k)

    def on_missing(self, k):
        return np.zeros(4)

class Half:
    def __init__(self, setup):
        pass

    def on_sample(self, k, imu):
        return np.zeros(4)
"""


@pytest.fixture()
def user_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    name = f"user_ctl_{tmp_path.name.replace('-', '_')}"
    (tmp_path / f"{name}.py").write_text(USER_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def test_built_ins_implement_the_protocol() -> None:
    setup = ControllerSetup(nominal=resolve_vehicle(None).params)
    assert set(CONTROLLERS) <= set(registered())
    for name in ("passive", "lqg"):
        assert isinstance(make_controller(name, setup), Controller)
    assert isinstance(Plant(resolve_vehicle(None)), PlantModel)
    assert make_controller("lqg", setup).phase == "waiting"  # asks for a campaign


def test_preview_needs_the_speed() -> None:
    with pytest.raises(ValueError, match="road speed"):
        make_controller("preview-lqg", ControllerSetup())
    assert isinstance(make_controller("preview-lqg", ControllerSetup(speed_mps=20.0)),
                      LqgController)


def test_a_user_class_by_module_and_name(user_module: str) -> None:
    ctl = make_controller(f"{user_module}:Gain", ControllerSetup(options={"gain": "3"}))
    ctl.new_sequence("road_test")
    cmd = as_command(ctl.on_sample(2, np.zeros(6)))
    assert cmd.forces.tolist() == [6.0] * 4 and not cmd.posts
    assert ctl.sequences == ["road_test"]


def test_bad_specs_are_one_clear_error(user_module: str) -> None:
    with pytest.raises(BenchError, match="lacks new_sequence, on_missing"):
        make_controller(f"{user_module}:Half", ControllerSetup())
    with pytest.raises(BenchError, match="has no 'Nope'"):
        factory(f"{user_module}:Nope")
    with pytest.raises(BenchError, match="cannot import"):
        factory("no_such_module_here:X")
    with pytest.raises(BenchError, match="expected one of passive, lqg"):
        factory("skyhook-not-registered")


def test_answers_are_checked() -> None:
    assert as_command([1, 2, 3, 4]).forces.tolist() == [1.0, 2.0, 3.0, 4.0]
    c = Command(np.ones(4), np.zeros(4), np.zeros(4), "x", posts=True)
    assert as_command(c) is c
    for bad in ([1, 2, 3], [1, 2, 3, np.nan]):
        with pytest.raises(ValueError, match="4 finite forces"):
            as_command(bad)
    assert Passive().on_sample(0, np.zeros(6)).tolist() == [0.0] * 4


def test_entry_point_group_registers_a_name(tmp_path: Path) -> None:
    """An installed distribution's entry point (a real dist-info on the path) is found."""
    (tmp_path / "ep_ctl.py").write_text(USER_MODULE)
    info = tmp_path / "ep_ctl-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-ctl\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\ngain = ep_ctl:Gain\n")
    code = textwrap.dedent("""
        from controller import ControllerSetup
        from tools.controllers import make_controller, registered
        print(registered()["gain"], make_controller("gain", ControllerSetup()).on_sample(1, None))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT, env={"PYTHONPATH": f"{ROOT}:{tmp_path}", "PATH": ""},
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ep_ctl:Gain", "[2.", "2.", "2.", "2.]"]


def test_simulate_rejects_an_unknown_controller() -> None:
    out = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--controller",
                          "nope"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "--controller 'nope'" in out.stderr


def _simulate(*extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--controller",
                           "examples.skyhook:Skyhook", "--road", "bumpy", "--json", "-",
                           *extra], capture_output=True, text=True, cwd=ROOT, timeout=300)


def test_controller_options_reach_the_users_class() -> None:
    import json

    default, soft = _simulate(), _simulate("--controller-option", "zeta=0.2")
    assert default.returncode == 0 and soft.returncode == 0, default.stderr + soft.stderr
    a, b = json.loads(default.stdout)["metrics"], json.loads(soft.stdout)["metrics"]
    # less skyhook damping (zeta 0.2 instead of the default 0.7): more body motion
    assert b["rms_zddot_m"] > a["rms_zddot_m"]
    bad = _simulate("--controller-option", "zeta")
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0
    assert "--controller-option 'zeta': expected KEY=VALUE" in bad.stderr
