"""Decoded signals are a node's MCAP default: ``/can/decoded/<Message>`` beside the raw frames,
decoded by the writer process; ``--no-mcap-decoded`` leaves the frames only."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from tools.cli import main


def _topics(path: Path) -> set[str]:
    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return {c.topic for c in summary.channels.values()}


@pytest.mark.parametrize(("flag", "decoded"), [(None, True), ("--mcap-decoded", True),
                                               ("--no-mcap-decoded", False)])
def test_plant_mcap_decoded_topics_by_default(tmp_path: Path, flag: str | None,
                                              decoded: bool) -> None:
    out = tmp_path / "plant.mcap"
    argv = ["sim", "-i", "virtual", "-c", f"mcap_decoded_{flag}", "--duration", "0.3",
            "--mcap", str(out)]
    assert main(argv if flag is None else [*argv, flag]) == 0
    topics = _topics(out)
    assert "/can/frames" in topics
    assert ("/can/decoded/PLANT_Status" in topics) is decoded  # sent even at 0 ticks
    assert not decoded or {t for t in topics if t.startswith("/can/decoded/")} <= {
        "/can/decoded/PLANT_Status", "/can/decoded/IMU_X", "/can/decoded/IMU_Y",
        "/can/decoded/IMU_Z"}
