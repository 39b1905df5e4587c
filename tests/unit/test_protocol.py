"""The protocol constants come from the DBC, each defined once; every project error has one root."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from bridge import protocol
from bridge.dbc import load_database
from bridge.errors import BenchError
from sim.roads import make_road

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("bridge", "sim", "controller", "tools", "fullcar", "bench_suite")


def test_frame_ids_are_the_dbc_s() -> None:
    db = load_database()
    assert {m.name: m.frame_id for m in db.messages} == {f.name: f.value for f in
                                                          protocol.FrameId}
    assert db.get_message_by_name("ACT_FL").frame_id == protocol.FrameId.ACT_FL


@pytest.mark.parametrize(("enum", "message", "signal"), [
    ("Phase", "CTRL_Status", "Phase"), ("PlantMode", "PLANT_Status", "Mode"),
    ("PlantMode", "PLANT_FD", "Mode"), ("BenchCommand", "BENCH_Command", "Command"),
    ("ControllerMode", "BENCH_Command", "ControllerMode"), ("ActuatorMode", "ACT_RR", "Mode"),
    ("RoadId", "BENCH_Command", "RoadId")])
def test_codes_are_the_dbc_choices(enum: str, message: str, signal: str) -> None:
    choices = load_database().get_message_by_name(message).get_signal_by_name(signal).choices
    assert {str(v): k for k, v in choices.items()} == {
        m.name: m.value for m in getattr(protocol, enum)}


def test_derived_names() -> None:
    assert protocol.ACT == ("ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR")
    assert protocol.CORNERS == ("FL", "FR", "RL", "RR")
    assert [protocol.FrameId[n] for n in protocol.POST] == [0x20, 0x21, 0x22, 0x23]
    assert protocol.Phase(5).name == "closed_loop"


@pytest.mark.parametrize("name", protocol.ROAD_NAMES)
def test_every_road_id_is_a_road_the_plant_makes(name: str) -> None:
    road = make_road(name, 10.0, 0.1, 2.5, 500.0, 0)
    assert road.v.shape == (50, 4)


def _defined_once(names: set[str]) -> list[str]:
    """Module-level assignments to ``names`` outside bridge/protocol.py (file:line)."""
    hits = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if path.name == "protocol.py" and pkg == "bridge":
                continue
            for node in ast.parse(path.read_text(encoding="utf-8")).body:
                targets = node.targets if isinstance(node, ast.Assign) else []
                for t in targets:
                    for n in ast.walk(t):
                        if isinstance(n, ast.Name) and n.id in names:
                            hits.append(f"{path.relative_to(ROOT)}:{node.lineno} {n.id}")
    return hits


def test_no_copy_of_the_protocol_constants() -> None:
    assert _defined_once({"PHASES", "ACT", "POST", "CORNERS", "MODES", "ROAD_NAMES",
                          "CMD_ROAD", "CMD_STOP", "CMD_CAMPAIGN", "PLANT_CAMPAIGN",
                          "PLANT_ROAD", "PLANT_IDLE", "CTRL_STATUS_ID"}) == []


def _exception_classes() -> list[tuple[str, ast.ClassDef]]:
    out = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                    out.append((f"{path.relative_to(ROOT)}", node))
    return out


def test_every_project_error_derives_from_the_root() -> None:
    import importlib

    classes = _exception_classes()
    assert len(classes) >= 5
    for file, node in classes:
        module = importlib.import_module(file.removesuffix(".py").replace("/", "."))
        cls = getattr(module, node.name)
        assert issubclass(cls, BenchError), f"{file}: {node.name}"
