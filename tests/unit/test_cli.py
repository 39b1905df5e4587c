"""The ``bench`` CLI imports only the subcommand it runs (node start-up time)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tools.cli import build_parser, main

PROBE = (
    "import json, sys; from tools.cli import build_parser; build_parser({cmd!r}); "
    "print(json.dumps(sorted(m for m in sys.modules if m.startswith('tools.cmd_'))))"
)
SOME = ("sim", "control", "run", "monitor", "replay", "simulate")


def _cmd_modules(cmd: str | None) -> list[str]:
    out = subprocess.run([sys.executable, "-c", PROBE.format(cmd=cmd)], capture_output=True,
                         text=True, check=True, timeout=120).stdout
    return list(json.loads(out))


def test_one_subcommand_imports_only_its_module() -> None:
    assert _cmd_modules("replay") == ["tools.cmd_replay"]


def test_help_and_unknown_commands_still_list_every_subcommand(
    capsys: pytest.CaptureFixture[str],
) -> None:
    for parser in (build_parser(), build_parser("no_such")):
        text = parser.format_help()
        assert all(name in text for name in SOME)
    with pytest.raises(SystemExit) as info:
        main(["no_such"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice" in err and all(f"'{name}'" in err for name in SOME)
