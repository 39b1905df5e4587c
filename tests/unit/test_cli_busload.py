"""``bench busload``: loads scale with rate and bitrate; exact stuffing <= the worst case."""

from __future__ import annotations

import json

import pytest

from tools.cli import main
from tools.cmd_busload import load_rows


def test_load_scales_with_rate_and_bitrate() -> None:
    rows = load_rows([500.0, 1000.0], [500_000, 1_000_000], 2_000_000)
    by = {(r["profile"], r["phase"], r["rate_hz"], r["bitrate"]): r for r in rows}
    for profile in ("classic", "fd"):
        for phase in ("closed loop", "campaign"):
            slow = by[(profile, phase, 500.0, 1_000_000)]["load_percent"]
            fast = by[(profile, phase, 1000.0, 1_000_000)]["load_percent"]
            # the 10 Hz status frames do not double with the loop rate
            assert 1.9 < fast / slow <= 2.0
    for r in rows:
        if r["profile"] == "classic":
            assert r["load_percent"] <= r["worst_case_percent"]
            half = by[(r["profile"], r["phase"], r["rate_hz"], 500_000)]["load_percent"]
            full = by[(r["profile"], r["phase"], r["rate_hz"], 1_000_000)]["load_percent"]
            assert half == pytest.approx(2 * full)
    # the campaign adds the four post frames per tick on classic CAN
    assert (by[("classic", "campaign", 500.0, 1_000_000)]["load_percent"]
            > by[("classic", "closed loop", 500.0, 1_000_000)]["load_percent"])


def test_cli_json_and_bad_rate(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["busload", "--rate", "250", "-b", "250000", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["rate_hz"] for r in rows} == {250.0}
    assert main(["busload", "--rate", "0"]) == 2
    assert "--rate" in capsys.readouterr().err
