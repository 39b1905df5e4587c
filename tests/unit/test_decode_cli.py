"""``bench decode`` behaves as ``cantools decode``: candump text on stdin, choice names, unknown
ids and wrong lengths named, shortest floats, the E2E verdict of the bench's frames; a DBC that
lacks the bench's messages of the log is refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import pytest

from bridge.codec import Codec
from bridge.logs import write_frames
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]

TINY_DBC = """VERSION ""
NS_ :
BS_:
BU_: PLANT CTRL
BO_ 256 WheelAccel: 4 PLANT
 SG_ AccelFL : 0|16@1- (0.00002,0) [-30|30] "m/s^2" CTRL
 SG_ Gear : 16|8@1+ (1,0) [0|3] "" CTRL
VAL_ 256 Gear 0 "park" 1 "drive" ;
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("decode")
    dbc = root / "tiny.dbc"
    dbc.write_text(TINY_DBC)
    frames = [
        can.Message(timestamp=1.0, arbitration_id=256, is_extended_id=False,
                    data=(82).to_bytes(2, "little") + bytes([1, 0])),  # 82 * 2e-5 = 0.00164
        can.Message(timestamp=2.0, arbitration_id=0x555, is_extended_id=False, data=b"\x01"),
        can.Message(timestamp=3.0, arbitration_id=256, is_extended_id=False, data=bytes(10)),
        can.Message(timestamp=4.0, arbitration_id=256, is_extended_id=False, data=bytes(4)),
    ]
    log = root / "d.log"
    write_frames(log, frames)
    return dbc, log


def _json_rows(capsys: pytest.CaptureFixture[str], argv: list[str]) -> list[dict[str, object]]:
    assert main(argv) == 0
    return [json.loads(x) for x in capsys.readouterr().out.splitlines()]


def test_rows_choices_unknown_ids_and_wrong_lengths(tiny: tuple[Path, Path],
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    dbc, log = tiny
    rows = _json_rows(capsys, ["decode", str(log), "--dbc", str(dbc), "--json"])
    assert [r["timestamp"] for r in rows] == [1.0, 2.0, 3.0, 4.0]
    assert rows[0]["signals"] == {"AccelFL": 0.00164, "Gear": "drive"}
    assert "0.00164," in json.dumps(rows[0])  # the shortest round-trip float
    assert rows[1]["error"] == "Unknown frame id 1365 (0x555)"
    assert rows[2]["error"] == "Wrong data size: 10 instead of 4 bytes"
    assert rows[3]["signals"] == {"AccelFL": 0.0, "Gear": "park"}
    rows = _json_rows(capsys, ["decode", str(log), "--dbc", str(dbc), "--json", "--no-choices"])
    assert rows[0]["signals"] == {"AccelFL": 0.00164, "Gear": 1}
    assert main(["decode", str(log), "--dbc", str(dbc)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert "WheelAccel(AccelFL: 0.00164 m/s^2, Gear: drive)" in table[0]
    assert "Unknown frame id 1365" in table[1] and "Wrong data size" in table[2]


def test_csv_header_and_help(tiny: tuple[Path, Path], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    dbc, log = tiny
    out = tmp_path / "d.csv"
    assert main(["decode", str(log), "--dbc", str(dbc), "--csv", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == "timestamp,message,signal,value,e2e"
    assert lines[1:3] == ["1.0,WheelAccel,AccelFL,0.00164,", "1.0,WheelAccel,Gear,drive,"]
    assert len(lines) == 1 + 2 * 2
    said = capsys.readouterr().out
    assert "2 frames decoded" in said and "1 unknown id, 1 wrong length" in said
    help_text = subprocess.run([sys.executable, "-m", "tools.cli", "decode", "--help"],
                               capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert "timestamp,message,signal,value,e2e" in " ".join(help_text.split())


def test_candump_screen_on_stdin_with_e2e_verdicts(tmp_path: Path) -> None:
    codec = Codec()
    ok = codec.encode("IMU_X", {"AccelX": 0.5, "RollRate": 0.00164, "Seq": 1})
    again = can.Message(arbitration_id=ok.arbitration_id, is_extended_id=False, data=ok.data)
    bad = bytearray(ok.data)
    bad[0] ^= 0xFF

    def line(data: bytes) -> str:
        return f" (1700000000.000000)  vcan0  018   [8]  {' '.join(f'{b:02X}' for b in data)}\n"

    text = line(bytes(ok.data)) + line(bytes(again.data)) + line(bytes(bad))
    run = subprocess.run([sys.executable, "-m", "tools.cli", "decode", "-", "--json"],
                         input=text, capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    rows = [json.loads(x) for x in run.stdout.splitlines()]
    assert [r.get("e2e") for r in rows[:2]] == ["ok", "repeated"]
    assert rows[0]["signals"]["RollRate"] == 0.00164 and rows[0]["message"] == "IMU_X"
    assert rows[2]["e2e"] == "crc_error"


def test_a_dbc_lacking_the_bench_messages_of_the_log_is_refused(
        tiny: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dbc, _ = tiny
    codec = Codec()
    frames = [codec.encode("IMU_X", {"AccelX": 0.1 * k, "RollRate": 0.0, "Seq": k})
              for k in range(5)]
    for k, m in enumerate(frames):
        m.timestamp = 1.0 + k
    log = tmp_path / "bench.log"
    write_frames(log, frames)
    assert main(["decode", str(log), "--dbc", str(dbc)]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and "has no message IMU_X (5 frames)" in err[0]
    # on stdin (a live candump) the rows flow until the missing message is met
    run = subprocess.run([sys.executable, "-m", "tools.cli", "decode", "-", "--dbc", str(dbc)],
                         input=log.read_text(), capture_output=True, text=True, cwd=ROOT)
    err = run.stderr.strip().splitlines()
    assert run.returncode == 2 and len(err) == 1 and "has no message IMU_X (2 frames)" in err[0]
    assert len(run.stdout.splitlines()) == 1  # the first IMU_X frame, as unknown to the DBC
