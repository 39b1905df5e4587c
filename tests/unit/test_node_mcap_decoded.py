"""``--mcap-decoded``: a node's MCAP gains the decoded-signal topics; without it, frames only."""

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


@pytest.mark.parametrize("decoded", [False, True])
def test_plant_mcap_decoded_topics_only_when_asked(tmp_path: Path, decoded: bool) -> None:
    out = tmp_path / "plant.mcap"
    argv = ["sim", "-i", "virtual", "-c", f"mcap_decoded_{decoded}", "--duration", "0.3",
            "--mcap", str(out)]
    assert main([*argv, "--mcap-decoded"] if decoded else argv) == 0
    topics = _topics(out)
    assert "/can/frames" in topics
    assert ("/can/decoded/IMU_Z" in topics) is decoded
