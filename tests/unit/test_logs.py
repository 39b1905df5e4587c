"""Every log format through bridge.logs with the real Vector/PEAK fixture logs, tolerant reading,
and the ``bench convert`` / ``bench decode`` commands."""

from __future__ import annotations

import gzip
import importlib.util
import json
from pathlib import Path

import can
import pytest
from can.io.asc import ASCReader

from bridge.logs import (
    READERS,
    LogReadReport,
    iter_frames,
    read_frames,
    unsupported,
    write_frames,
)
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures" / "real-logs"
REAL = sorted(p for p in FIXTURES.iterdir() if p.suffix in (".asc", ".blf", ".trc", ".gz"))
# frame counts from the fixtures' README (python-can 4.6.1)
COUNTS = {"logfile.asc": 20, "logfile_errorframes.asc": 12, "test_CanFdMessage64.asc": 2,
          "issue_1905.blf": 22, "test_CanFdMessage64.blf": 2, "test_CanMessage.blf": 2,
          "test_CanMessage2.blf": 2, "test_CanMessage_V2_1.trc": 11,
          "test_CanErrorFrameExt.blf": 2, "test_CanMessage.asc.gz": 2,
          "cantools_pcan_v2_1.trc": 7}
FORMATS = [".mcap", ".blf", ".asc", ".log", ".csv", ".trc"]
READ_ONLY_FROM_PLUGINS = [".mf4"]  # python-can with the optional asammdf

TINY_DBC = """VERSION ""
NS_ :
BS_:
BU_: PLANT CTRL
BO_ 256 WheelAccel: 4 PLANT
 SG_ AccelFL : 0|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
 SG_ AccelFR : 16|16@1- (0.001,0) [-30|30] "m/s^2" CTRL
"""


def _malformed(m: can.Message) -> bool:
    """Fixture frames no real bus carries: classic dlc > 8, FD remote, 11-bit id > 0x7FF."""
    return ((not m.is_fd and m.dlc > 8) or (m.is_fd and m.is_remote_frame)
            or (not m.is_extended_id and m.arbitration_id > 0x7FF))


def _expected(m: can.Message, fmt: str) -> dict[str, object]:
    """The fields of ``m`` that format ``fmt`` keeps (the table in bridge/logs.py)."""
    e: dict[str, object] = {
        "id": m.arbitration_id, "ext": m.is_extended_id, "remote": m.is_remote_frame,
        "error": m.is_error_frame, "fd": m.is_fd, "brs": m.bitrate_switch,
        "esi": m.error_state_indicator, "dlc": m.dlc, "data": bytes(m.data),
        "channel": m.channel, "rx": m.is_rx,
    }
    if fmt in (".asc", ".blf", ".log") and m.is_error_frame:
        e["fd"], e["rx"] = False, True
        del e["dlc"]  # BLF's error frames carry a dlc byte python-can's writers do not keep
    if fmt == ".log":
        e["channel"] = None if m.channel is None or m.is_error_frame else f"can{m.channel}"
        if m.is_remote_frame:
            e["dlc"] = 0
    if fmt == ".trc":
        e.update(channel=(m.channel or 0) + 1 if isinstance(m.channel, int) else 1)
    return e


def _got(m: can.Message, fmt: str = "") -> dict[str, object]:
    got = {"id": m.arbitration_id, "ext": m.is_extended_id, "remote": m.is_remote_frame,
            "error": m.is_error_frame, "fd": m.is_fd, "brs": m.bitrate_switch,
            "esi": m.error_state_indicator, "dlc": m.dlc, "data": bytes(m.data),
            "channel": m.channel, "rx": m.is_rx}
    if fmt in (".asc", ".blf", ".log") and m.is_error_frame:
        del got["dlc"]
    return got


@pytest.mark.parametrize("src", REAL, ids=lambda p: p.name)
def test_reads_real_logs_as_python_can_does(src: Path) -> None:
    ours = list(iter_frames(src))
    # ASC: absolute times from the header's date (python-can's default is relative to 0)
    if src.suffix == ".gz":  # python-can's LogReader passes no options to a gzipped reader
        with ASCReader(gzip.open(src, "rt"), relative_timestamp=False) as reader:
            theirs = list(reader)
    else:
        theirs = list(can.LogReader(str(src), relative_timestamp=False))
    assert len(ours) == len(theirs) == COUNTS[src.name]
    for a, b in zip(ours, theirs, strict=True):
        assert _got(a) == _got(b) and a.timestamp == b.timestamp


HAVE_MF4 = importlib.util.find_spec("asammdf") is not None
ROUND_TRIP = FORMATS + [".asc.gz", ".log.gz", ".csv.gz", ".trc.gz"] + (
    [".mf4"] if HAVE_MF4 else [])


@pytest.mark.parametrize("fmt", ROUND_TRIP)
@pytest.mark.parametrize("src", REAL, ids=lambda p: p.name)
def test_round_trip_every_format(src: Path, fmt: str, tmp_path: Path) -> None:
    # through bench convert: the frames the format can hold (trc: classic data frames)
    frames = [m for m in iter_frames(src) if unsupported(fmt, m) is None]
    out = tmp_path / f"out{fmt}"
    assert main(["convert", str(src), str(out), "--drop-unsupported"]) == 0
    back, rep = read_frames(out)
    assert rep.complete, rep
    fmt = fmt.removesuffix(".gz")
    if fmt in (".mcap", ".csv"):  # keep everything, exactly
        assert len(back) == len(frames)
        for a, b in zip(frames, back, strict=True):
            assert _got(a) == _got(b) and a.timestamp == b.timestamp
        return
    assert len(back) == len(frames)
    if not frames:
        return
    pairs = list(zip(frames, back, strict=True))
    if fmt != ".blf":  # blf keeps even malformed frames; the text formats normalise them
        pairs = [(a, b) for a, b in pairs if not _malformed(a)]
    kept, back = [a for a, _ in pairs], [b for _, b in pairs]
    if not pairs:
        return
    for a, b in pairs:
        assert _got(b, fmt) == _expected(a, fmt), (a, b)
    rel = fmt in (".asc", ".blf", ".trc", ".mf4")  # these store times from the file start
    t0a, t0b = (kept[0].timestamp, back[0].timestamp) if rel else (0.0, 0.0)
    for a, b in zip(kept, back, strict=True):
        tol = 1.1e-6 if fmt != ".trc" else 1.1e-4
        assert (b.timestamp - t0b) == pytest.approx(a.timestamp - t0a, abs=tol)


def test_fd_frames_kept_where_the_format_keeps_them(tmp_path: Path) -> None:
    frames = list(iter_frames(FIXTURES / "issue_1905.blf"))
    assert all(m.is_fd and len(m.data) == 64 for m in frames)
    for fmt in (".mcap", ".blf", ".asc", ".log"):
        write_frames(tmp_path / f"fd{fmt}", frames)
        back = list(iter_frames(tmp_path / f"fd{fmt}"))
        assert [(m.is_fd, m.bitrate_switch, bytes(m.data)) for m in back] == [
            (m.is_fd, m.bitrate_switch, bytes(m.data)) for m in frames]


def test_unknown_extension_names_the_supported_ones(tmp_path: Path) -> None:
    p = tmp_path / "x.pcap"
    p.write_bytes(b"")
    with pytest.raises(ValueError, match=r"\.pcap.*\.asc.*\.blf.*\.mcap"):
        list(iter_frames(p))
    with pytest.raises(FileNotFoundError):
        list(iter_frames(tmp_path / "missing.asc"))
    assert set(READERS) == set(FORMATS + READ_ONLY_FROM_PLUGINS)


def _many(n: int = 400) -> list[can.Message]:
    return [can.Message(timestamp=100 + k * 0.001, arbitration_id=0x100 + k % 16,
                        data=k.to_bytes(4, "little"), channel=0) for k in range(n)]


@pytest.mark.parametrize("fmt", [".mcap", ".blf", ".asc", ".log"])
def test_truncated_logs_read_what_is_readable(fmt: str, tmp_path: Path) -> None:
    full = tmp_path / f"full{fmt}"
    if fmt == ".mcap":  # small chunks, so that a cut lands among the frames, not in the index
        from bridge.mcap_log import McapLogger

        with McapLogger(full, chunk_size=1024) as log:
            for m in _many():
                log.on_message_received(m)
    else:
        write_frames(full, _many())
    data = full.read_bytes()
    cut = tmp_path / f"cut{fmt}"
    cut.write_bytes(data[: int(len(data) * 0.6) + 1])
    with pytest.raises(ValueError, match="stopped at"):
        list(iter_frames(cut))
    rep = LogReadReport(str(cut), fmt)
    got = list(iter_frames(cut, tolerant=True, report=rep))
    assert not rep.complete and rep.error and rep.stopped_at is not None
    assert rep.frames == len(got) and 0 < len(got) < 400
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in _many()[: len(got)]]
    assert "stopped at" in str(rep)


@pytest.mark.parametrize("fmt", [".blf", ".log"])
def test_corrupted_logs_skip_or_stop_at_the_damage(fmt: str, tmp_path: Path) -> None:
    full = tmp_path / f"full{fmt}"
    write_frames(full, _many())
    bad = bytearray(full.read_bytes())
    mid = len(bad) // 2
    bad[mid : mid + 16] = b"\x00garbage line\n\x00\x00"
    p = tmp_path / f"bad{fmt}"
    p.write_bytes(bytes(bad))
    rep = LogReadReport(str(p), fmt)
    got = list(iter_frames(p, tolerant=True, report=rep))
    assert not rep.complete and rep.stopped_at is not None
    want = [bytes(m.data) for m in _many()]
    if fmt == ".log":  # the damaged lines are skipped, the read goes on
        assert rep.skipped >= 1 and 400 - 3 <= len(got) < 400
        kept = iter(want)
        assert all(any(g == w for w in kept) for g in (bytes(m.data) for m in got))
    else:
        assert len(got) < 400 and [bytes(m.data) for m in got] == want[: len(got)]


def test_convert_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = FIXTURES / "logfile.asc"
    out = tmp_path / "a.mcap"
    assert main(["convert", str(src), str(out)]) == 0
    assert len(list(iter_frames(out))) == 20
    assert main(["convert", str(src), str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["convert", str(out), str(tmp_path / "b.blf"), "--force"]) == 0
    back = list(iter_frames(tmp_path / "b.blf"))
    assert [bytes(m.data) for m in back] == [bytes(m.data) for m in iter_frames(src)]
    assert main(["convert", str(src), str(tmp_path / "c.trc")]) == 2
    err = capsys.readouterr().err
    assert "cannot hold" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c.trc").exists()
    assert main(["convert", str(src), str(tmp_path / "c.trc"), "--drop-unsupported"]) == 0
    assert main(["convert", str(src), str(tmp_path / "c.xyz")]) == 2


def test_decode_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import cantools

    dbc = tmp_path / "tiny.dbc"
    dbc.write_text(TINY_DBC)
    db = cantools.database.load_file(str(dbc))
    assert isinstance(db, cantools.database.can.Database)
    msg = db.get_message_by_name("WheelAccel")
    frames = [can.Message(timestamp=1.0 + k, arbitration_id=256, is_extended_id=False,
                          data=msg.encode({"AccelFL": 0.1 * k, "AccelFR": -1.0}))
              for k in range(3)] + [can.Message(timestamp=9.0, arbitration_id=0x555, data=b"")]
    log = tmp_path / "d.log"
    write_frames(log, frames)
    assert main(["decode", str(log), "--dbc", str(dbc), "--json"]) == 0
    rows = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [r["message"] for r in rows] == ["WheelAccel"] * 3 + [None]
    assert [r["signals"]["AccelFL"] for r in rows[:3]] == pytest.approx([0.0, 0.1, 0.2])
    assert rows[3]["error"] == "Unknown frame id 1365 (0x555)"
    out_csv = tmp_path / "d.csv"
    assert main(["decode", str(log), "--dbc", str(dbc), "--csv", str(out_csv)]) == 0
    assert len(out_csv.read_text().splitlines()) == 1 + 3 * 2
    assert main(["decode", str(log), "--dbc", str(tmp_path / "none.dbc")]) == 2


def test_gzipped_blf_reads_as_python_can(tmp_path: Path) -> None:
    """python-can reads NAME.blf.gz (it refuses to write one): so do we, and say where a cut
    one ends."""
    src = FIXTURES / "issue_1905.blf"
    gz = tmp_path / "x.blf.gz"
    with gzip.open(gz, "wb") as f:
        f.write(src.read_bytes())
    ours, theirs = list(iter_frames(gz)), list(can.LogReader(str(gz)))
    assert len(ours) == 22 and [_got(m) for m in ours] == [_got(m) for m in theirs]
    cut = tmp_path / "cut.blf.gz"
    cut.write_bytes(gz.read_bytes()[:-40])
    frames, rep = read_frames(cut, tolerant=True)
    assert not rep.complete and rep.truncated and rep.unit == "byte" and len(frames) <= 22
    with pytest.raises(ValueError, match=r"write log format '\.blf\.gz'"):
        write_frames(tmp_path / "y.blf.gz", ours)
