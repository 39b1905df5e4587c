"""Writers and readers agree, on random frames (hypothesis, seeded): classic, FD, remote and error
frames, 11- and 29-bit ids, channels and directions through every writer of bridge.logs, read
back by bridge.logs as python-can reads the same file, with what the format keeps unchanged."""

from __future__ import annotations

import gzip
import importlib.util
import tempfile
from pathlib import Path
from typing import Any

import can
import pytest
from can.io.asc import ASCReader
from can.io.canutils import CanutilsLogReader
from can.io.trc import TRCReader
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.logs import read_frames, unsupported, write_frames

HAVE_MF4 = importlib.util.find_spec("asammdf") is not None
FORMATS = [".mcap", ".blf", ".asc", ".log", ".csv", ".trc", ".asc.gz", ".log.gz", ".csv.gz",
           ".trc.gz"] + ([".mf4"] if HAVE_MF4 else [])
#: python-can's own reader of each format, with the options bridge.logs reads it with
#: (.mcap and the bench's .csv have no reader in python-can itself).
THEIRS: dict[str, Any] = {".asc": lambda f: ASCReader(f, relative_timestamp=False),
                          ".log": CanutilsLogReader, ".trc": TRCReader}
FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]


@st.composite
def frame(draw: Any) -> can.Message:
    kind = draw(st.sampled_from(["classic", "fd", "remote", "error"]))
    ext = draw(st.booleans())
    ident = draw(st.integers(0, 0x1FFFFFFF if ext else 0x7FF))
    common: dict[str, Any] = {"channel": draw(st.sampled_from([None, 0, 1, 3])),
                              "is_rx": draw(st.booleans()), "is_extended_id": ext}
    if kind == "error":  # python-can error frames: SocketCAN's error class in the id
        return can.Message(is_error_frame=True, arbitration_id=draw(st.sampled_from(
            [0, 0x80, 0x20000080])), dlc=8, data=draw(st.binary(min_size=8, max_size=8)),
            channel=common["channel"], is_rx=common["is_rx"])
    if kind == "remote":
        return can.Message(arbitration_id=ident, is_remote_frame=True,
                           dlc=draw(st.integers(0, 8)), **common)
    if kind == "fd":
        n = draw(st.sampled_from(FD_LENGTHS))
        return can.Message(arbitration_id=ident, is_fd=True, bitrate_switch=draw(st.booleans()),
                           error_state_indicator=draw(st.booleans()),
                           data=draw(st.binary(min_size=n, max_size=n)), **common)
    return can.Message(arbitration_id=ident, data=draw(st.binary(max_size=8)), **common)


@st.composite
def logs(draw: Any) -> list[can.Message]:
    frames = draw(st.lists(frame(), min_size=1, max_size=10))
    t = 1_700_000_000 + draw(st.integers(0, 10**6))
    us = 0
    for m in frames:  # increasing times on a 1 us grid (every text format prints 1 us)
        us += draw(st.integers(1, 5_000_000))
        m.timestamp = t + us / 1e6
    return frames


def _fields(m: can.Message) -> tuple[Any, ...]:
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame, m.is_fd,
            m.bitrate_switch, m.error_state_indicator, m.dlc, bytes(m.data), m.channel, m.is_rx)


def _python_can(path: Path, fmt: str) -> list[can.Message] | None:
    """What python-can's own reader makes of ``path`` (None where it has none)."""
    base = fmt.removesuffix(".gz")
    if base == ".mf4":
        from can.io.mf4 import MF4Reader

        with MF4Reader(str(path)) as r:
            return list(r)
    if base == ".blf":
        return list(can.LogReader(str(path)))
    if base not in THEIRS:
        return None
    opened = gzip.open(path, "rt") if fmt.endswith(".gz") else path.open()  # noqa: SIM115
    with THEIRS[base](opened) as r:  # the reader closes it
        return list(r)


def _kept(m: can.Message, fmt: str) -> tuple[Any, ...]:
    """The fields of ``m`` every format keeps (the error frames' id, dlc and data, and the
    channel, follow each format's own rules: the module table of bridge.logs)."""
    if m.is_error_frame:
        return (True,)
    dlc = 0 if (m.is_remote_frame and fmt.startswith(".log")) else m.dlc
    return (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_fd, m.bitrate_switch,
            m.error_state_indicator, dlc, bytes(m.data), m.is_rx)


@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(frames=logs())
def test_random_frames_through_every_writer_read_back(frames: list[can.Message]) -> None:
    with tempfile.TemporaryDirectory() as root:
        for fmt in FORMATS:
            keep = [m for m in frames if unsupported(fmt, m) is None]
            path = Path(root) / f"x{fmt}"
            write_frames(path, keep)
            ours, rep = read_frames(path)
            assert rep.complete, (fmt, rep)
            theirs = _python_can(path, fmt)
            if theirs is not None:  # exactly as python-can reads the same file
                assert [(_fields(m), m.timestamp) for m in ours] == [
                    (_fields(m), m.timestamp) for m in theirs], fmt
            assert len(ours) == len(keep), fmt
            if fmt in (".mcap", ".csv", ".csv.gz"):  # these keep every field, times exact
                assert [(_fields(m), m.timestamp) for m in ours] == [
                    (_fields(m), m.timestamp) for m in keep], fmt
                continue
            assert [_kept(m, fmt) for m in ours] == [_kept(m, fmt) for m in keep], fmt
            if keep:  # times from the first frame, to the formats' 1 us
                t0a, t0b = keep[0].timestamp, ours[0].timestamp
                for a, b in zip(keep, ours, strict=True):
                    assert b.timestamp - t0b == pytest.approx(a.timestamp - t0a, abs=1.1e-6)


def test_asc_keeps_its_absolute_start_through_mcap(tmp_path: Path) -> None:
    """An ASC log's header date is its start: converted to MCAP it stays on that date."""
    src = Path(__file__).resolve().parents[1] / "fixtures" / "real-logs" / "logfile.asc"
    frames, _ = read_frames(src)
    with ASCReader(str(src), relative_timestamp=False) as r:
        want = [m.timestamp for m in r]
    assert want[0] > 1.5e9  # the header's 2017 date, not 1970
    write_frames(tmp_path / "x.mcap", frames)
    assert [m.timestamp for m in read_frames(tmp_path / "x.mcap")[0]] == want


def test_trc_header_names_the_file_not_the_temporary_one(tmp_path: Path) -> None:
    from tools.cli import main

    src = tmp_path / "in.log"
    write_frames(src, [can.Message(timestamp=1.0, arbitration_id=1, data=b"\x01")])
    for name in ("out.trc", "out.trc.gz"):
        assert main(["convert", str(src), str(tmp_path / name)]) == 0
        path = tmp_path / name
        with gzip.open(path, "rt") if name.endswith(".gz") else path.open() as f:
            text = f.read()
        assert f";   {path.absolute()}\n" in text and ".part" not in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.log", "out.trc", "out.trc.gz"]


@pytest.mark.skipif(not HAVE_MF4, reason="the optional asammdf package is not installed")
def test_mf4_through_convert_and_python_can(tmp_path: Path) -> None:
    from tools.cli import main

    src = Path(__file__).resolve().parents[1] / "fixtures" / "real-logs" / "logfile.asc"
    assert main(["convert", str(src), str(tmp_path / "x.mf4")]) == 0
    assert main(["convert", str(tmp_path / "x.mf4"), str(tmp_path / "y.mcap")]) == 0
    a, b = read_frames(src)[0], read_frames(tmp_path / "y.mcap")[0]
    assert len(a) == len(b) == 20
    pairs = [(x, y) for x, y in zip(a, b, strict=True)
             if not (x.is_fd and x.is_remote_frame)]  # an "FD remote" frame: no such thing
    assert len(pairs) == 19
    assert [_kept(x, ".mf4") for x, _ in pairs] == [_kept(y, ".mf4") for _, y in pairs]
