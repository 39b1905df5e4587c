"""The two MCAP files of the session's ``bench run`` as Foxglove users read them: the DBC and the
run configuration attached on both sides (and the model on the controller's), ``/events`` as
``foxglove.Log`` (checked against the schema the foxglove-sdk package publishes), every message
valid against its channel's schema (a spread sample of each large topic: jsonschema takes
~0.4 ms a message, the plant's file has ~400,000), ``/plant/truth`` by name."""

from __future__ import annotations

import json

import pytest
from _lockstep import LockstepRun

pytest.importorskip("foxglove")

from _foxglove_checks import check_file_schemas, read_mcap

from bridge.dbc import DEFAULT_DBC
from sim.truth import TOPIC, TRUTH_FIELDS

SCHEMA_SAMPLE = 400  # messages of each topic validated, spread over the whole run


@pytest.mark.bus
@pytest.mark.parametrize("node", ["plant", "controller"])
def test_both_nodes_attach_dbc_and_config_and_log_foxglove_events(lockstep_run: LockstepRun,
                                                                  node: str) -> None:
    f = read_mcap(lockstep_run.folder / f"{node}.mcap", per_topic=SCHEMA_SAMPLE)
    att = f["attachments"]
    assert att["suspension.dbc"].data == DEFAULT_DBC.read_bytes()
    assert att["suspension.dbc"].media_type == "text/x-dbc"
    config = json.loads(att["config.json"].data)
    assert config["node"] == node
    assert config["argv"][1] == ("sim" if node == "plant" else "control")
    assert config["options"]["mcap"].endswith(f"{node}.mcap")
    if node == "controller":
        assert "model.npz" in att
    check_file_schemas(f["topics"])
    events = f["topics"]["/events"][2]
    assert {e["name"] for e in events} == {node}
    assert all(e["message"].startswith(e["kind"]) for e in events)


@pytest.mark.bus
def test_plant_truth_has_named_fields_and_events_name_their_actuator(
        lockstep_run: LockstepRun) -> None:
    f = read_mcap(lockstep_run.folder / "plant.mcap", topics=[TOPIC, "/events"])
    _, schema, rows = f["topics"][TOPIC]
    assert list(schema["properties"]) == list(TRUTH_FIELDS)
    assert rows and all(list(r) == list(TRUTH_FIELDS) for r in rows)
    road = [r for r in rows if r["mode"] == 2]
    assert road and max(abs(r["F_fl"]) for r in road) > 1.0  # the active test pushed
    assert max(abs(r["defl_rr"]) for r in road) > 1e-4  # the bumpy road moved the car
    events = f["topics"]["/events"][2]
    for e in events:
        if e["kind"] in ("actuator_timeout", "actuator_recovered"):
            assert e["actuator"] in ("FL", "FR", "RL", "RR")
            assert e["level"] == (3 if e["kind"] == "actuator_timeout" else 2)
    assert any(e["kind"] == "actuator_recovered" for e in events)
