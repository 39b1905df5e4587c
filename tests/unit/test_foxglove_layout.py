"""The Foxglove layout in the repository is the one ``tools.foxglove_layout`` makes, and every
series it plots is a field the plant logs."""

from __future__ import annotations

import json

from sim.truth import TOPIC, TRUTH_FIELDS
from tools.foxglove_layout import LAYOUT_FILE, layout_json


def _leaves(node: object) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict) and node["direction"] in ("row", "column")
    return _leaves(node["first"]) + _leaves(node["second"])


def test_layout_file_is_current_and_plots_logged_fields() -> None:
    assert LAYOUT_FILE.read_text() == layout_json()
    layout = json.loads(LAYOUT_FILE.read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)  # every panel placed once
    plotted = [p["value"] for pid, c in panels.items() if pid.startswith("Plot!")
               for p in c["paths"]]
    assert plotted and all(v.startswith(TOPIC + ".") for v in plotted)
    assert {v.split(".", 1)[1] for v in plotted} <= set(TRUTH_FIELDS)
    titles = " ".join(c.get("title", "") for c in panels.values())
    for what in ("IMU", "forces", "deflections"):
        assert what in titles
    logs = [c for pid, c in panels.items() if pid.startswith("RosOut!")]
    assert [c["topicToRender"] for c in logs] == ["/events"]
