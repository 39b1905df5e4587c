"""The Foxglove layout of the bench (``layouts/suspension-bench.json``).

Plots of the plant's ``/plant/truth`` (IMU specific force and rates as sent, actuator forces
applied, suspension and tyre deflections, road inputs, per corner) beside a Log panel of
``/events`` (levels and node names). It fits a plant's MCAP (``plant.mcap``) and the plant's live
view (``bench sim --foxglove``, ``bench run --foxglove``). Regenerate the file with
``python -m tools.foxglove_layout layouts/suspension-bench.json`` (a test checks it is current).
Written by hand: a few panels in the JSON that Foxglove's *Export layout* writes and *Import
from file* reads (the foxglove-sdk package's ``foxglove.layouts`` writes another format, for
its notebook widget and the Foxglove API).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from sim.truth import TOPIC, TRUTH_FIELDS

LAYOUT_FILE = Path(__file__).resolve().parents[1] / "layouts" / "suspension-bench.json"


def _per_corner(prefix: str) -> tuple[str, ...]:
    """The truth fields ``<prefix>_<corner>``, in fullcar's corner order."""
    return tuple(n for n in TRUTH_FIELDS if n.startswith(prefix + "_") and n.count("_") == 1)


#: (panel title, y-axis label, truth fields)
PLOTS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("IMU specific force", "m/s^2", ("imu_ax", "imu_ay", "imu_az")),
    ("IMU rates", "rad/s", ("imu_p", "imu_q", "imu_r")),
    ("Actuator forces", "N", _per_corner("F")),
    ("Suspension deflections", "m", _per_corner("defl")),
    ("Tyre deflections", "m", _per_corner("tyre")),
    ("Road inputs", "m/s", _per_corner("q")),
)
EVENTS = "/events"


def _plot(title: str, unit: str, fields: tuple[str, ...]) -> dict[str, Any]:
    return {"title": f"{title} [{unit}]", "paths": [
        {"value": f"{TOPIC}.{f}", "enabled": True, "timestampMethod": "receiveTime",
         "label": f} for f in fields],
        "showLegend": True, "legendDisplay": "floating", "xAxisVal": "timestamp",
        "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True}


def _column(ids: list[str]) -> str | dict[str, Any]:
    """A mosaic column of equal panels (nested binary splits, as Foxglove stores them)."""
    if len(ids) == 1:
        return ids[0]
    return {"first": ids[0], "second": _column(ids[1:]), "direction": "column",
            "splitPercentage": round(100 / len(ids), 3)}


def build_layout() -> dict[str, Any]:
    """The layout in the format of Foxglove's *Import from file* (``configById`` with panel
    ids ``Type!id``: ``Plot`` panels and the Log panel, whose type is ``RosOut``; ``layout``
    the mosaic tree)."""
    config: dict[str, Any] = {}
    ids = []
    for i, plot in enumerate(PLOTS):
        pid = f"Plot!truth{i}"
        config[pid] = _plot(*plot)
        ids.append(pid)
    log_id = "RosOut!events"
    config[log_id] = {"topicToRender": EVENTS, "minLogLevel": 1, "searchTerms": [],
                      "nameFilter": {}}
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1},
            "layout": {"first": _column(ids), "second": log_id, "direction": "row",
                       "splitPercentage": 72}}


def layout_json() -> str:
    """The layout file's text (indented JSON, one trailing newline)."""
    return json.dumps(build_layout(), indent=1) + "\n"


def main(argv: list[str]) -> int:
    """``python -m tools.foxglove_layout [OUT]``: write the layout (default: stdout)."""
    text = layout_json()
    if argv:
        Path(argv[0]).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
