"""Every layout ``candump`` prints reads as python-can reads the ``candump -l`` file of the same
frames (bridge.candump_text through bridge.logs), from a file and from standard input."""

from __future__ import annotations

import subprocess
import sys
from datetime import datetime
from pathlib import Path

import can
import pytest

from bridge.candump_text import to_log_line
from bridge.logs import read_frames, write_frames

T0 = 1_700_000_000.25


def _frames() -> list[can.Message]:
    return [
        can.Message(timestamp=T0, arbitration_id=0x123, is_extended_id=False,
                    data=bytes([0x11, 0x22, 0x33, 0x44]), channel="vcan0"),
        can.Message(timestamp=T0 + 0.001001, arbitration_id=0x12345678, data=bytes(range(8)),
                    channel="vcan0", is_rx=False),
        can.Message(timestamp=T0 + 0.0025, arbitration_id=0x7FF, is_extended_id=False,
                    is_remote_frame=True, dlc=0, channel="vcan0"),
        can.Message(timestamp=T0 + 0.003, arbitration_id=0x1C, is_extended_id=False, is_fd=True,
                    bitrate_switch=True, data=bytes(range(12)), channel="vcan1"),
        can.Message(timestamp=T0 + 0.004, arbitration_id=0x1C, is_extended_id=False, is_fd=True,
                    error_state_indicator=True, data=bytes(range(64)), channel="vcan1"),
        can.Message(timestamp=T0 + 0.005, arbitration_id=0x100, is_extended_id=False, data=b"",
                    channel="vcan0"),
    ]


def _screen(m: can.Message, ts: str, x: bool, ascii_: bool) -> str:
    """The line can-utils' candump prints for ``m`` (its lib.c layout)."""
    ident = f"{m.arbitration_id:08X}" if m.is_extended_id else f"{m.arbitration_id:03X}"
    n = len(m.data)
    length = f" [{n:02d}]" if m.is_fd else f"   [{n}]"
    data = "  remote request" if m.is_remote_frame else "".join(f" {b:02X}" for b in m.data)
    if m.is_remote_frame:
        length = f"   [{m.dlc}]"
    extra = ""
    if x:
        extra = f"  {'RX' if m.is_rx else 'TX'} {'B' if m.bitrate_switch else '-'} " \
                f"{'E' if m.error_state_indicator else '-'} "
    tail = ""
    if ascii_ and not m.is_fd and not m.is_remote_frame:
        tail = "   " * (8 - n) + "   '" + "".join(
            chr(b) if 0x20 <= b < 0x7F else "." for b in m.data) + "'"
    return f"{ts} {m.channel}{extra}  {ident}{length} {data}{tail}".rstrip() + "\n"


def _stamp(mode: str, m: can.Message, prev: float, first: float) -> str:
    def fmt(t: float, width: int) -> str:
        us = round(t * 1e6)
        return f"({us // 1_000_000:0{width}d}.{us % 1_000_000:06d})"

    if mode == "":
        return ""
    if mode == "-ta":
        return fmt(m.timestamp, 10)
    if mode == "-tA":
        us = round(m.timestamp * 1e6)
        dt = datetime.fromtimestamp(us // 1_000_000)
        return f"({dt:%Y-%m-%d %H:%M:%S}.{us % 1_000_000:06d})"
    if mode == "-td":
        return fmt(m.timestamp - prev, 3)
    return fmt(m.timestamp - first, 3)  # -tz


def _expected_time(mode: str, m: can.Message, prev: float, first: float) -> float:
    if mode == "":
        return 0.0
    if mode in ("-ta", "-tA"):
        return round(m.timestamp, 6)
    return round(m.timestamp - (prev if mode == "-td" else first), 6)


@pytest.mark.parametrize("ascii_", [False, True], ids=["", "-a"])
@pytest.mark.parametrize("x", [False, True], ids=["", "-x"])
@pytest.mark.parametrize("mode", ["", "-ta", "-tA", "-td", "-tz"])
def test_every_screen_layout_reads_as_the_log_file(mode: str, x: bool, ascii_: bool,
                                                   tmp_path: Path) -> None:
    frames = _frames()
    log = tmp_path / "ref.log"
    write_frames(log, frames)
    ref = list(can.LogReader(str(log)))
    lines, want_t, prev = [], [], frames[0].timestamp
    for m in frames:
        lines.append(_screen(m, _stamp(mode, m, prev, frames[0].timestamp), x, ascii_))
        want_t.append(_expected_time(mode, m, prev, frames[0].timestamp))
        prev = m.timestamp
    screen = tmp_path / "screen.log"
    screen.write_text("".join(lines))
    got, rep = read_frames(screen)
    assert rep.complete and len(got) == len(ref)
    for a, b, t in zip(got, ref, want_t, strict=True):
        assert (a.arbitration_id, a.is_extended_id, a.is_remote_frame, a.is_fd,
                bytes(a.data), a.channel) == (b.arbitration_id, b.is_extended_id,
                                               b.is_remote_frame, b.is_fd, bytes(b.data),
                                               b.channel)
        assert a.timestamp == pytest.approx(t, abs=1e-6)
        if x:  # direction and the FD flags are printed only with -x
            assert (a.is_rx, a.bitrate_switch, a.error_state_indicator) == (
                b.is_rx, b.bitrate_switch, b.error_state_indicator)


def test_error_frames_and_notes_and_damage() -> None:
    err = "  can0  20000080   [8]  00 00 00 00 00 00 00 00   ERRORFRAME"
    assert to_log_line(err) == "(0.000000) can0 20000080#0000000000000000"
    assert to_log_line("  can0  123   [3]  11 22") is None  # fewer bytes than its length
    assert to_log_line("  can0  123   [9]  " + " 00" * 9) is None  # classic: at most 8
    assert to_log_line("(1.5) can0 123#1122") == "(1.5) can0 123#1122"
    assert to_log_line("(1.5) can0 123#112") is None  # odd hex digits


def test_stdin_and_a_damaged_line_in_the_middle(tmp_path: Path) -> None:
    text = ("(1.000000) can0 123#11\n"
            "not a candump line\n"
            "  can0  124   [1]  22\n"
            " (2023-12-19 12:04:45.485261)  can0  TX - -  125   [1]  33\n")
    code = ("import sys; from bridge.logs import LogReadReport, iter_frames; "
            "r = LogReadReport('-', '.log'); "
            "print([hex(m.arbitration_id) for m in iter_frames('-', tolerant=True, report=r)]); "
            "print(r.skipped, r.stopped_at)")
    out = subprocess.run([sys.executable, "-c", code], input=text, capture_output=True,
                         text=True, check=True).stdout.splitlines()
    assert out == ["['0x123', '0x124', '0x125']", "1 2"]
