"""Damaged logs through every reader of ``bridge.logs``: what is readable is read, exactly, and
the report says where it stopped and why. Also: empty files, directories, the real
vendor logs damaged, DBC/codec lookups by a wrong name.

The CLI side (convert/decode/replay keeping the good frames, exit 2) is in
``test_cli_bad_input.py``.
"""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import can
import pytest
from can.io.blf import BLFWriter
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.codec import Codec
from bridge.dbc import load_database, message_by_name
from bridge.logs import LogReadReport, iter_frames, read_frames, write_frames
from bridge.mcap_log import McapLogger

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "tests" / "fixtures" / "real-logs"
FORMATS = [".mcap", ".blf", ".asc", ".log", ".csv", ".trc"]
TEXT = [".asc", ".log", ".csv", ".trc"]
N = 300


def _frames(n: int = N) -> list[can.Message]:
    return [can.Message(timestamp=100 + k * 0.001, arbitration_id=0x100 + k % 16,
                        data=k.to_bytes(4, "little"), channel=0) for k in range(n)]


def _write(path: Path) -> Path:
    """``N`` frames in the format of ``path`` (MCAP and BLF in many small chunks/containers)."""
    if path.suffix == ".mcap":
        with McapLogger(path, chunk_size=1024) as log:
            for m in _frames():
                log.on_message_received(m)
    elif path.suffix == ".blf":
        with BLFWriter(str(path), max_container_size=1024) as blf:
            for m in _frames():
                blf.on_message_received(m)
    else:
        write_frames(path, _frames())
    return path


@functools.cache
def _good(ext: str) -> bytes:
    with tempfile.TemporaryDirectory() as root:
        return _write(Path(root) / f"good{ext}").read_bytes()


@pytest.fixture(scope="module")
def good() -> dict[str, bytes]:
    return {ext: _good(ext) for ext in FORMATS}


def _payloads(frames: list[can.Message]) -> list[bytes]:
    return [bytes(m.data) for m in frames]


def _subsequence(got: list[bytes], want: list[bytes]) -> bool:
    """``got`` is ``want`` with some items left out, in order (nothing invented or altered)."""
    it = iter(want)
    return all(any(g == w for w in it) for g in got)


def _check_skipped(path: Path, at_line: int) -> LogReadReport:
    """Tolerant read of a text log with damaged line(s): they are skipped and counted, the
    frames around them read; strict read: ValueError at the first damaged line."""
    frames, rep = read_frames(path, tolerant=True)
    assert not rep.complete and rep.error and rep.stopped_at == at_line
    assert rep.skipped >= 1 or rep.truncated
    assert rep.frames == len(frames) and len(frames) >= N - 3
    assert _subsequence(_payloads(frames), _payloads(_frames()))
    with pytest.raises(ValueError, match=f"stopped at line {at_line}"):
        list(iter_frames(path))
    return rep


def _check_prefix(path: Path) -> LogReadReport:
    """Tolerant read: incomplete, the frames an exact prefix, the report consistent; strict
    read: ValueError carrying the same report."""
    frames, rep = read_frames(path, tolerant=True)
    assert not rep.complete and rep.error and rep.stopped_at is not None
    assert rep.frames == len(frames) < N
    assert _payloads(frames) == _payloads(_frames()[: len(frames)])
    with pytest.raises(ValueError, match=f"{len(frames)} frames read, stopped at {rep.unit}"):
        list(iter_frames(path))
    return rep


@pytest.mark.parametrize("ext", FORMATS)
def test_cut_file_reads_up_to_the_cut(ext: str, good: dict[str, bytes], tmp_path: Path) -> None:
    data = good[ext]
    p = tmp_path / f"cut{ext}"
    p.write_bytes(data[: len(data) * 6 // 10 + 3])
    rep = _check_prefix(p)
    if rep.unit == "line":
        assert rep.stopped_at == data[: len(data) * 6 // 10 + 3].count(b"\n") + 1
    else:
        assert 0 <= rep.stopped_at <= len(data) * 6 // 10 + 3  # type: ignore[operator]
    assert rep.frames > 0


@pytest.mark.parametrize("ext", FORMATS)
def test_corrupted_bytes_are_skipped_or_stop_the_read(ext: str, good: dict[str, bytes],
                                                     tmp_path: Path) -> None:
    data = bytearray(good[ext])
    at = len(data) // 2
    if ext == ".mcap":  # land inside a chunk's records, not in an index (that needs no read)
        at = data.index(b"\x06", at)  # opcode 0x06 = Chunk
        at += 40
    data[at: at + 12] = b"\x00\xff junk \x01\x02\xfe"
    p = tmp_path / f"bad{ext}"
    p.write_bytes(bytes(data))
    if ext in TEXT:  # the damaged line is skipped, counted, and the read goes on
        _check_skipped(p, bytes(data[:at]).count(b"\n") + 1)
    else:
        rep = _check_prefix(p)
        assert rep.stopped_at <= at  # type: ignore[operator]


@pytest.mark.parametrize("ext", FORMATS)
def test_empty_file(ext: str, tmp_path: Path) -> None:
    p = tmp_path / f"empty{ext}"
    p.write_bytes(b"")
    frames, rep = read_frames(p, tolerant=True)
    assert frames == []
    if ext in (".log", ".trc"):  # what their writers leave for 0 frames
        assert rep.complete
    else:
        assert not rep.complete and "empty file" in str(rep)
        with pytest.raises(ValueError, match="empty file"):
            list(iter_frames(p))


def test_directory_and_missing_file(tmp_path: Path) -> None:
    (tmp_path / "x.asc").mkdir()
    with pytest.raises(IsADirectoryError, match="is a directory"):
        list(iter_frames(tmp_path / "x.asc"))
    with pytest.raises(FileNotFoundError, match="no such log file"):
        list(iter_frames(tmp_path / "y.blf"))


def test_real_asc_with_a_damaged_line_is_skipped_and_named(tmp_path: Path) -> None:
    """python-can's ASC reader skips a line it cannot parse silently; we count and name it."""
    src = REAL / "logfile.asc"
    lines = src.read_bytes().split(b"\n")
    whole = list(iter_frames(src))
    target = next(i for i, ln in enumerate(lines) if b"18EBFF00x" in ln)  # a data frame
    relative = list(can.LogReader(str(src)))  # python-can's default: times from 0, as printed
    before = sum(1 for m in relative if m.timestamp < float(lines[target].split()[0]) - 1e-9)
    for junk in (b"\xff\xfe", b"\x00"):
        damaged = lines.copy()
        damaged[target] = damaged[target][:20] + junk + damaged[target][22:]
        p = tmp_path / "damaged.asc"
        p.write_bytes(b"\n".join(damaged))
        frames, rep = read_frames(p, tolerant=True)
        assert rep.stopped_at == target + 1 and not rep.complete and rep.skipped == 1
        assert _payloads(frames) == _payloads(whole[:before] + whole[before + 1:])
    # a frame line cut short (python-can reads it as a frame with 2 of its 8 data bytes), and
    # one that still looks like a frame line but gives none
    for cut, why in ((b"   3.098426 1  18EBFF00x       Rx d 8 01 A0", "2 data bytes"),
                     (b"   3.098426 1  18EBFF00x       Rx d", "not a valid")):
        damaged = lines.copy()
        damaged[target] = cut
        p.write_bytes(b"\n".join(damaged))
        frames, rep = read_frames(p, tolerant=True)
        assert rep.stopped_at == target + 1 and why in str(rep) and rep.skipped == 1
        assert _payloads(frames) == _payloads(whole[:before] + whole[before + 1:])
        with pytest.raises(ValueError, match=f"stopped at line {target + 1}"):
            list(iter_frames(p))


def test_real_trc_cut_in_its_last_line_and_real_blf_cut(tmp_path: Path) -> None:
    trc = REAL / "test_CanMessage_V2_1.trc"  # PEAK: no newline after the last line
    assert read_frames(trc, tolerant=True)[1].complete
    text = trc.read_bytes()
    p = tmp_path / "cut.trc"
    p.write_bytes(text[: text.rstrip().rfind(b" ")])  # the last frame loses its last byte
    frames, rep = read_frames(p, tolerant=True)
    assert not rep.complete and rep.frames == len(list(iter_frames(trc))) - 1
    blf = REAL / "issue_1905.blf"
    data = blf.read_bytes()
    p = tmp_path / "cut.blf"
    p.write_bytes(data[: len(data) - 7])
    frames, rep = read_frames(p, tolerant=True)
    assert not rep.complete and rep.unit == "byte" and rep.stopped_at is not None
    assert _payloads(frames) == _payloads(list(iter_frames(blf))[: len(frames)])


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ext=st.sampled_from([".mcap", ".blf", ".asc", ".log", ".csv"]), where=st.floats(0.05, 0.95),
       junk=st.binary(min_size=1, max_size=8).filter(lambda b: any(c < 9 or c > 126 for c in b)))
def test_random_non_text_damage_is_never_read_as_frames(ext: str, where: float, junk: bytes,
                                                        tmp_path: Path) -> None:
    """Bytes no text log holds are skipped with their line (any damage inside an MCAP chunk,
    CRC-checked, or a BLF container ends the read there): every frame read is one that was
    written, in order, none is invented or altered."""
    data = bytearray(_good(ext))
    at = int(len(data) * where)
    if ext == ".mcap":
        at = data.index(b"\x06", at) + 40 if b"\x06" in data[at:] else at
    data[at: at + len(junk)] = junk
    p = tmp_path / f"h{ext}"
    p.write_bytes(bytes(data))
    frames, rep = read_frames(p, tolerant=True)
    assert rep.frames == len(frames)
    if ext in TEXT:
        assert _subsequence(_payloads(frames), _payloads(_frames()))
    else:
        assert _payloads(frames) == _payloads(_frames()[: len(frames)])
    if ext in TEXT and b"\n" not in junk:
        assert not rep.complete  # a damaged line is never skipped silently


def test_wrong_message_and_signal_names_are_named() -> None:
    with pytest.raises(ValueError, match=r"unknown CAN message 'IMU_Q'.*expected one of"):
        message_by_name("IMU_Q")
    codec = Codec(node="PLANT")
    with pytest.raises(ValueError, match=r"unknown CAN message 'IMU_Q'"):
        codec.encode("IMU_Q", {})
    with pytest.raises(ValueError, match=r"unknown signal\(s\) \['Ax_typo'\]: expected \["):
        codec.encode("IMU_X", {"Ax_typo": 1.0})
    with pytest.raises(ValueError, match="CRC"):
        codec.encode("IMU_X", {"CRC": 1})


def test_bad_dbc_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="not found"):
        load_database(tmp_path / "none.dbc")
    garbled = tmp_path / "garbled.dbc"
    garbled.write_text("BO_ 1 x\nSG_ :::: nope\n")
    with pytest.raises(ValueError, match=r"garbled\.dbc could not be parsed"):
        load_database(garbled)
    no_e2e = tmp_path / "no_e2e.dbc"
    no_e2e.write_text('VERSION ""\nNS_ :\nBS_:\nBU_: A B\n'
                      'BO_ 1792 Foo: 4 A\n SG_ X : 0|16@1- (0.001,0) [-30|30] "m" B\n')
    with pytest.raises(ValueError, match="Foo: no CRC signal"):
        Codec(no_e2e)
