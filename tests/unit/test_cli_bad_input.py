"""Bad input to every ``bench`` subcommand: one line on stderr naming the problem, exit code 2,
no traceback, and no existing output file touched.

Runs ``tools.cli.main`` in-process. Commands that would open a bus get ``-i virtual`` (python-can's
in-process bus) or a bad interface name, plus a short ``--duration``/``--plant-timeout``, so that
a regression (a check made after the bus opens) ends in a second instead of hanging; only the
udp_multicast case runs as a subprocess (marked ``bus``). Damaged logs through the CLI are here;
the readers themselves are in ``test_log_damage.py``.
"""

from __future__ import annotations

import functools
import subprocess
import sys
from pathlib import Path

import can
import pytest
from can.io.blf import BLFWriter

from bridge.logs import iter_frames, write_frames
from bridge.mcap_log import McapLogger
from tools.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
SEDAN = (ROOT / "sim" / "vehicles" / "paper_sedan.toml").read_text()
SENTINEL = b"an earlier result that must survive\n"
OTHER_DBC = ('VERSION ""\nNS_ :\nBS_:\nBU_: A B\n'
             'BO_ 1792 Foo: 4 A\n SG_ X : 0|16@1- (0.001,0) [-30|30] "m" B\n')


def _frames(n: int = 400) -> list[can.Message]:
    return [can.Message(timestamp=100 + k * 0.001, arbitration_id=0x100 + k % 16,
                        data=k.to_bytes(4, "little"), channel=0) for k in range(n)]


def _middle_chunk(path: Path) -> int:
    """Byte offset of the middle Chunk record of an MCAP file."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    from bridge.mcap_io import CountingReader

    starts = []
    with path.open("rb") as f:
        counting = CountingReader(f)
        before = 0
        for record in StreamReader(counting, emit_chunks=True).records:  # type: ignore[arg-type]
            if isinstance(record, Chunk):
                starts.append(before)
            before = counting.count
    return starts[len(starts) // 2]


@pytest.fixture(scope="module")
def d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of good, cut, corrupted and otherwise bad inputs."""
    root = tmp_path_factory.mktemp("bad-input")
    for ext in (".log", ".asc", ".csv", ".trc"):
        write_frames(root / f"good{ext}", _frames())
    with BLFWriter(str(root / "good.blf"), max_container_size=2048) as blf:  # many containers
        for m in _frames():
            blf.on_message_received(m)
    with McapLogger(root / "good.mcap", chunk_size=1024) as log:
        for m in _frames():
            log.on_message_received(m)
    for ext in (".log", ".asc", ".blf", ".csv", ".trc", ".mcap"):
        data = (root / f"good{ext}").read_bytes()
        (root / f"cut{ext}").write_bytes(data[: len(data) * 6 // 10 + 1])
        (root / f"empty{ext}").write_bytes(b"")
    for ext in (".log", ".asc", ".blf", ".csv", ".trc"):
        bad = bytearray((root / f"good{ext}").read_bytes())
        mid = len(bad) // 2
        bad[mid: mid + 16] = b"\x00garbage line\n\x00\x00"
        (root / f"bad{ext}").write_bytes(bytes(bad))
    bad = bytearray((root / "good.mcap").read_bytes())
    at = _middle_chunk(root / "good.mcap") + 40  # inside its compressed records
    bad[at: at + 16] = bytes(range(16))
    (root / "bad.mcap").write_bytes(bytes(bad))
    (root / "folder.log").mkdir()
    (root / "garbled.dbc").write_text("BO_ this is not\nVERSION \x01 SG_ ::::\n")
    (root / "empty.dbc").write_text("")
    (root / "other.dbc").write_text(OTHER_DBC)
    (root / "bad_toml.toml").write_text("ms = = 3\n")
    (root / "neg_mass.toml").write_text(SEDAN.replace("\nms = ", "\nms = -", 1))
    (root / "missing_key.toml").write_text(
        "\n".join(ln for ln in SEDAN.splitlines() if not ln.startswith("kf")) + "\n")
    (root / "unknown_key.toml").write_text("wheels = 4\n" + SEDAN)
    (root / "latin1.toml").write_bytes("name = 'Prüfstand'\n".encode("latin-1") + SEDAN.encode())
    (root / "summary.json").write_text("{not json")  # --from <root>
    return root


def bad(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str,
        keep: tuple[Path, ...] = ()) -> str:
    """Run ``bench argv``; assert exit 2, one stderr line with every needle, ``keep`` untouched."""
    before = {p: p.read_bytes() for p in keep}
    rc = main(argv)
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert rc == 2, (argv, cap.err)
    assert "Traceback" not in cap.err + cap.out
    assert len(lines) == 1, cap.err
    assert lines[0].startswith(f"bench {argv[0]}: error: "), lines[0]
    for needle in needles:
        assert needle.lower() in lines[0].lower(), (needle, lines[0])
    for p, data in before.items():
        assert p.read_bytes() == data, f"{p} was changed by a failing command"
    return lines[0]


# (argv with {d} for the fixture folder, words the error line must hold). Every subcommand of
# `bench --help` must appear (test_every_subcommand_is_covered).
SIM = ["sim", "-i", "virtual", "--duration", "1"]
CTRL = ["control", "-i", "virtual", "--plant-timeout", "1"]
RUN = ["run", "-i", "virtual", "--start-timeout", "1", "--out", "{d}/run"]
CASES: list[tuple[list[str], tuple[str, ...]]] = [
    # offline simulation: rates, roads, vehicle files, outputs
    (["simulate", "--rate", "0"], ("--rate", "> 0")),
    (["simulate", "--controller", "nope"], ("--controller", "expected one of", "PKG.MODULE")),
    (["simulate", "--controller", "no_such_mod:X"], ("--controller", "cannot import")),
    (["test", "{d}/none.toml"], ("scenario", "not found")),
    (["control", "--controller", "nope"], ("--controller", "expected one of")),
    (["sim", "--plant", "nothing"], ("--plant", "PKG.MODULE:NAME")),
    (["simulate", "--rate", "-5"], ("--rate", "-5")),
    (["simulate", "--rate", "nan"], ("--rate", "nan")),
    (["simulate", "--rate", "1e9"], ("--rate", "<= 100000")),
    (["simulate", "--rate", "inf"], ("--rate", "inf")),
    (["simulate", "--duration", "1e9"], ("duration", "ticks", "at most")),
    (["simulate", "--speed", "nan"], ("speed", "nan")),
    (["simulate", "--cg-shift", "5"], ("cg shift", "(-1, 1)")),
    (["simulate", "--force-limit", "-1", "--controller", "lqg"], ("--force-limit", "> 0")),
    (["simulate", "--vehicle", "{d}/none.toml"], ("none.toml", "not found")),
    (["simulate", "--vehicle", "{d}/folder.log"], ("folder.log", "directory")),
    (["simulate", "--vehicle", "{d}/bad_toml.toml"], ("bad_toml.toml", "TOML syntax")),
    (["simulate", "--vehicle", "{d}/neg_mass.toml"], ("'ms'", "> 0")),
    (["simulate", "--vehicle", "{d}/missing_key.toml"], ("missing key 'kf'",)),
    (["simulate", "--vehicle", "{d}/unknown_key.toml"], ("unknown key 'wheels'", "expected")),
    (["simulate", "--vehicle", "{d}/latin1.toml"], ("latin1.toml", "UTF-8")),
    (["simulate", "--vehicle", "no_such_car"], ("no_such_car", "expected one of")),
    (["simulate", "--json", "{d}/no/such/dir/x.json"], ("--json", "does not exist")),
    (["simulate", "--json", "{d}/folder.log"], ("--json", "directory")),
    # bus load: impossible rates and bitrates
    (["busload", "--rate", "0"], ("--rate",)),
    (["busload", "--rate", "1e9"], ("--rate", "<= 100000")),
    (["busload", "-b", "5000000"], ("--bitrate", "<= 1e+06")),
    (["busload", "--data-bitrate", "-5"], ("--data-bitrate", "> 0")),
    # the plant node
    ([*SIM, "--rate", "0"], ("--rate", "10 .. 2000")),
    ([*SIM, "--rate", "-5"], ("--rate",)),
    ([*SIM, "--rate", "nan"], ("--rate", "nan")),
    ([*SIM, "--rate", "1e9"], ("--rate", "10 .. 2000")),
    (["sim", "-i", "virtual", "--duration", "nan"], ("--duration", "nan")),
    ([*SIM, "--force-limit", "-5"], ("--force-limit", "> 0")),
    ([*SIM, "--force-rate-limit", "0"], ("--force-rate-limit", "> 0 N/s")),
    ([*SIM, "--force-ramp", "nan"], ("--force-ramp", "s")),
    ([*SIM, "--cg-shift", "3"], ("--cg-shift", "(-1, 1)")),
    ([*SIM, "--clock", "lockstep", "--lockstep-timeout", "-1"], ("--lockstep-timeout",)),
    ([*SIM, "--vehicle", "{d}/neg_mass.toml"], ("'ms'",)),
    ([*SIM, "--mcap", "{d}/no/such/dir/p.mcap"], ("--mcap", "does not exist")),
    ([*SIM, "--mcap", "{d}/folder.log"], ("--mcap", "directory")),
    ([*SIM, "--stats", "{d}/no/such/dir/s.json"], ("--stats", "does not exist")),
    ([*SIM, "--faults", "drop=2"], ("--faults", "drop")),
    ([*SIM, "--faults", "bogus=1"], ("--faults", "bogus")),
    ([*SIM, "--faults", "drop=abc"], ("--faults",)),
    ([*SIM, "--port", "5000"], ("--port", "udp_multicast")),
    (["sim", "-i", "nosuch", "--duration", "1"], ("nosuch", "python-can's interfaces")),
    (["sim", "-i", "socketcan", "-c", "nosuch0", "--duration", "1"], ("socketcan", "nosuch0")),
    ([*SIM, "-b", "0"], ("bitrate 0",)),
    ([*SIM, "--foxglove", "70000"], ("--foxglove", "0..65535")),
    # the controller node
    ([*CTRL, "--rate", "0"], ("--rate", "10 .. 2000")),
    ([*CTRL, "--rate", "1e9"], ("--rate",)),
    (["control", "-i", "virtual", "--plant-timeout", "nan"], ("--plant-timeout", "nan")),
    ([*CTRL, "--campaign-periods", "0"], ("--campaign-periods", ">= 2")),
    ([*CTRL, "--force-limit", "-1"], ("--force-limit",)),
    ([*CTRL, "--vehicle", "{d}/bad_toml.toml"], ("TOML syntax",)),
    ([*CTRL, "--model", "{d}/none.npz"], ("--model", "no such file")),
    ([*CTRL, "--model", "{d}/good.log"], ("good.log", "not a model file")),
    ([*CTRL, "--save-model", "{d}/no/such/dir/m.npz"], ("--save-model", "does not exist")),
    ([*CTRL, "--mcap", "{d}/folder.log"], ("--mcap", "directory")),
    ([*CTRL, "--faults", "delay=-2ms"], ("--faults",)),
    ([*CTRL, "--foxglove", "-1"], ("--foxglove", "0..65535")),
    (["control", "-i", "nosuch", "--plant-timeout", "1"], ("nosuch",)),
    # the whole bench
    ([*RUN, "--rate", "0"], ("--rate",)),
    ([*RUN, "--roads", "gravel"], ("--roads", "gravel", "bumpy")),
    ([*RUN, "--vehicle", "{d}/unknown_key.toml"], ("wheels",)),
    ([*RUN, "--campaign-periods", "1"], ("--campaign-periods",)),
    ([*RUN, "--model", "{d}/none.npz"], ("--model",)),
    ([*RUN, "--json", "{d}/no/such/dir/x.json"], ("--json",)),
    (["run", "-i", "virtual", "--start-timeout", "-1"], ("--start-timeout",)),
    (["run", "-i", "virtual", "--out", "{d}/good.log"], ("--out", "is a file")),
    (["run", "-i", "nosuch", "--out", "{d}/run"], ("nosuch",)),
    ([*RUN, "--foxglove", "65535"], ("--foxglove", "65534")),
    (["run", "-i", "virtual", "--out", "{d}/run"], ("-i virtual", "does not cross processes")),
    ([*SIM, "--timing", "f_clock=8000000"], ("--timing", "missing", "tseg1")),
    ([*SIM, "--timing", "f_clock=8M", "brp=1", "tseg1=5", "tseg2=2", "sjw=1"], ("--timing",)),
    ([*SIM, "--bus-kwargs", "novalue"], ("--bus-kwargs", "'novalue'", "NAME=VALUE")),
    ([*SIM, "--data-bitrate", "0"], ("data bitrate 0",)),
    # live monitor
    (["monitor", "-i", "virtual", "--once", "--dbc", "{d}/garbled.dbc"], ("garbled.dbc",)),
    (["monitor", "-i", "virtual", "--once", "--dbc", "{d}/none.dbc"], ("none.dbc", "not found")),
    (["monitor", "-i", "virtual", "--once", "--dbc", "{d}/other.dbc"], ("Foo", "CRC")),
    (["monitor", "-i", "virtual", "--duration", "nan"], ("--duration",)),
    (["monitor", "-i", "virtual", "--once", "--foxglove", "99999"], ("--foxglove", "0..65535")),
    (["monitor", "-i", "virtual", "--once", "--data-bitrate", "-1"], ("data_bitrate",)),
    (["monitor", "-i", "nosuch", "--once"], ("nosuch",)),
    (["monitor", "-i", "virtual", "--once", "--port", "5000"], ("--port", "udp_multicast")),
    # replay
    (["replay", "{d}/none.log", "-i", "virtual"], ("none.log", "no such file")),
    (["replay", "{d}/folder.log", "-i", "virtual"], ("folder.log", "directory")),
    (["replay", "{d}/good.xyz", "-i", "virtual"], (".xyz", "supported")),
    (["replay", "{d}/good.log", "-i", "virtual", "--speed", "0"], ("--speed",)),
    (["replay", "{d}/good.log", "-i", "virtual", "--speed", "inf"], ("--speed",)),
    (["replay", "{d}/good.log", "-i", "virtual", "--ids", "zz"], ("--ids", "zz")),
    (["replay", "{d}/good.log", "-i", "virtual", "--ids", "0x1FFFFFFFF"], ("--ids",)),
    (["replay", "{d}/good.log", "-i", "nosuch"], ("nosuch",)),
    (["replay", "{d}/good.log", "-i", "socketcan", "--port", "1"], ("--port", "udp_multicast")),
    (["replay", "{d}/empty.mcap", "-i", "virtual"], ("empty file",)),
    # decode
    (["decode", "{d}/none.log"], ("none.log", "no such file")),
    (["decode", "{d}/folder.log"], ("folder.log", "directory")),
    (["decode", "{d}/good.xyz"], (".xyz", "supported")),
    (["decode", "{d}/empty.blf"], ("empty file", "stopped at byte 0")),
    (["decode", "{d}/good.log", "--dbc", "{d}/garbled.dbc"], ("garbled.dbc", "not a readable")),
    (["decode", "{d}/good.log", "--dbc", "{d}/empty.dbc"], ("empty.dbc",)),
    (["decode", "{d}/good.log", "--dbc", "{d}/none.dbc"], ("--dbc", "no such file")),
    (["decode", "{d}/good.log", "--dbc", "{d}/other.dbc"], ("none of the 400 frames", "DBC")),
    (["decode", "{d}/good.log", "--csv", "{d}/no/such/dir/x.csv"], ("--csv", "not exist")),
    # plot
    (["plot", "{d}/none.log", "IMU_Z.AccelZ", "-o", "{d}/p.png"], ("none.log", "no such file")),
    (["plot", "{d}/good.log", "NoSuch.Sig", "-o", "{d}/p.png"], ("NoSuch.Sig", "matches no")),
    (["plot", "{d}/good.log", "IMU_Z.AccelZ", "-o", "{d}/p.txt"], ("p.txt", ".png")),
    (["plot", "{d}/good.log", "IMU_Z.AccelZ", "-o", "{d}/p.png"], ("none of its 400 frames",)),
    (["plot", "{d}/good.log", "IMU_Z.AccelZ", "-o", "{d}/no/such/dir/p.png"], ("not exist",)),
    (["plot", "{d}/good.log", "-", "-o", "{d}/p.png"], ("SIGNAL", "at least one")),
    # convert
    (["convert", "{d}/none.log", "{d}/o.asc"], ("none.log", "no such file")),
    (["convert", "{d}/folder.log", "{d}/o.asc"], ("folder.log", "directory")),
    (["convert", "{d}/good.log", "{d}/o.txt"], (".txt", "supported")),
    (["convert", "{d}/good.log", "{d}/no/such/dir/o.asc"], ("does not exist",)),
    (["convert", "{d}/good.log", "{d}/folder.log", "--force"], ("directory",)),
    (["convert", "{d}/good.log", "{d}/good.log", "--force"], ("same file",)),
    (["convert", "{d}/empty.mcap", "{d}/o.asc"], ("empty file", "nothing written")),
    # identify
    (["identify", "{d}/none.mcap"], ("none.mcap", "no such file")),
    (["identify", "{d}/folder.log"], ("directory",)),
    (["identify", "{d}/good.xyz"], (".xyz",)),
    (["identify", "{d}/good.log"], ("no complete campaign", "expected a log of a bench")),
    (["identify", "{d}/cut.mcap"], ("no complete campaign", "damaged", "stopped at byte")),
    (["identify", "{d}/good.log", "--rate", "0"], ("--rate",)),
    (["identify", "{d}/good.log", "--rate", "nan"], ("--rate",)),
    (["identify", "{d}/good.log", "--campaign-periods", "0"], ("--campaign-periods",)),
    (["identify", "{d}/good.log", "--vehicle", "{d}/neg_mass.toml"], ("'ms'",)),
    (["identify", "{d}/good.log", "--compare", "{d}/none.npz"], ("--compare",)),
    (["identify", "{d}/good.log", "--out", "{d}/no/such/dir/m.npz"], ("--out",)),
    # report
    (["report", "--jobs", "0"], ("--jobs",)),
    (["report", "--from", "{d}/folder.log"], ("--from", "summary.json")),
    (["report", "--from", "{d}"], ("summary.json", "not valid JSON")),
    (["report", "--out", "{d}/good.log"], ("--out", "is a file")),
    # fault campaign
    (["faults", "--duration", "0"], ("--duration",)),
    (["faults", "--jobs", "0"], ("--jobs",)),
    (["faults", "--cases", "no_such_case"], ("--cases", "no_such_case")),
    (["faults", "--model", "{d}/none.npz"], ("--model",)),
    (["faults", "--json", "{d}/no/such/dir/f.json"], ("--json", "does not exist")),
    (["faults", "--out", "{d}/good.log"], ("--out", "is a file")),
]


def _argv(argv: list[str], d: Path) -> list[str]:
    return [a.replace("{d}", str(d)) for a in argv]


@pytest.mark.parametrize(("argv", "needles"), CASES, ids=lambda v: " ".join(v)[:70]
                         if isinstance(v, list) else "")
def test_bad_input_is_one_line_exit_2(argv: list[str], needles: tuple[str, ...], d: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    if argv[0] not in _commands():
        pytest.skip(f"bench {argv[0]} does not exist here")
    bad(capsys, _argv(argv, d), *needles)


@functools.cache
def _commands() -> frozenset[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return frozenset(sub.choices or ())


def test_every_subcommand_is_covered() -> None:
    covered = {argv[0] for argv, _ in CASES}
    missing = _commands() - covered
    assert not missing, f"bench subcommands without a bad-input case: {sorted(missing)}"


def test_failing_commands_leave_existing_outputs_alone(d: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = d / "keep"
    out.mkdir(exist_ok=True)
    files = {n: out / n for n in ("x.csv", "x.json", "x.asc", "m.npz", "s.json", "p.mcap")}
    for p in files.values():
        p.write_bytes(SENTINEL)
    keep = tuple(files.values())
    bad(capsys, ["decode", str(d / "good.log"), "--dbc", str(d / "garbled.dbc"),
                 "--csv", str(files["x.csv"])], "garbled", keep=keep)
    bad(capsys, ["decode", str(d / "none.log"), "--csv", str(files["x.csv"])], keep=keep)
    bad(capsys, ["decode", str(d / "good.log"), "--dbc", str(d / "other.dbc"),
                 "--csv", str(files["x.csv"])], "none of", keep=keep)
    bad(capsys, ["simulate", "--rate", "0", "--json", str(files["x.json"])], keep=keep)
    bad(capsys, ["convert", str(d / "none.log"), str(files["x.asc"]), "--force"], keep=keep)
    bad(capsys, ["convert", str(d / "good.log"), str(files["x.asc"])], "exists", keep=keep)
    bad(capsys, ["convert", str(d / "empty.mcap"), str(files["x.asc"]), "--force"], keep=keep)
    bad(capsys, ["identify", str(d / "good.log"), "--out", str(files["m.npz"]),
                 "--json", str(files["x.json"])], "no complete campaign", keep=keep)
    bad(capsys, [*SIM, "--rate", "0", "--stats", str(files["s.json"]),
                 "--mcap", str(files["p.mcap"])], keep=keep)
    bad(capsys, [*CTRL, "--force-limit", "0", "--save-model", str(files["m.npz"]),
                 "--mcap", str(files["p.mcap"])], keep=keep)
    assert sorted(p.name for p in out.iterdir()) == sorted(files), "stray .part files left"


@pytest.mark.parametrize("ext", [".mcap", ".blf", ".asc", ".log", ".csv", ".trc"])
@pytest.mark.parametrize("kind", ["cut", "bad"])
def test_damaged_log_convert_keeps_the_good_frames_and_says_where(
        ext: str, kind: str, d: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    src = d / f"{kind}{ext}"
    out = tmp_path / "out.mcap"
    rc = main(["convert", str(src), str(out)])
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in cap.err
    assert "damaged" in lines[0] and ("stopped at" in lines[0] or "skipped" in lines[0])
    n = int(lines[0].split("read ")[1].split(" frames")[0])
    assert 0 < n < 400
    assert f"{n} good frames are in" in lines[0]
    back = [bytes(m.data) for m in iter_frames(out)]
    want = [bytes(m.data) for m in _frames()]
    if "stopped at" in lines[0]:  # a cut file: the frames before the cut
        assert back == want[:n]
    else:  # damaged lines skipped: the others, in order
        rest = iter(want)
        assert len(back) == n and all(any(b == w for w in rest) for b in back)


@pytest.mark.parametrize("ext", [".mcap", ".blf", ".asc", ".log"])
def test_damaged_log_decode_and_replay_report_where(ext: str, d: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    src = d / f"cut{ext}"
    dbc = tmp_path / "any.dbc"
    dbc.write_text('VERSION ""\nNS_ :\nBS_:\nBU_: A\n'
                   'BO_ 256 M0: 4 A\n SG_ V : 0|32@1+ (1,0) [0|4294967295] "" A\n')
    csv_out = tmp_path / "d.csv"
    assert main(["decode", str(src), "--dbc", str(dbc), "--csv", str(csv_out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "stopped at" in err[0] and "damaged" in err[0]
    values = [float(r.split(",")[3]) for r in csv_out.read_text().splitlines()[1:]]
    assert values and values == [float(k) for k in range(0, 400, 16)][: len(values)]
    assert main(["replay", str(src), "-i", "virtual", "--max-speed"]) == 2
    cap = capsys.readouterr()
    sent = int(cap.out.split("sent ")[1].split(" frames")[0])
    assert 0 < sent < 400
    assert cap.err.count("\n") == 1 and f"read {sent} frames" in cap.err


def test_process_exit_code_and_no_traceback(d: Path) -> None:
    """The real entry point: ``python -m tools.cli`` exits 2 with one line."""
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "decode", str(d / "cut.blf")],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "stopped at byte" in proc.stderr


@pytest.mark.bus
def test_bad_udp_multicast_group_is_one_line() -> None:
    proc = subprocess.run([str(ROOT / "scripts" / "hostlocal"), sys.executable, "-m",
                           "tools.cli", "sim", "-i", "udp_multicast", "-c", "ff02::1",
                           "--duration", "1"], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    err = proc.stderr.strip().splitlines()  # python-can's "not properly shut down" silenced
    assert len(err) == 1 and "udp_multicast" in err[0] and "IPv4" in err[0]


def test_identify_takes_its_settings_from_a_cut_controller_mcap(tmp_path: Path) -> None:
    """A killed controller's MCAP has no summary; its metadata record is still read."""
    from tools.cmd_identify import mcap_settings

    p = tmp_path / "controller.mcap"
    with McapLogger(p, chunk_size=1024) as log:
        log.metadata("controller", {"rate_hz": "1000", "method": "black-box"})
        for m in _frames():
            log.on_message_received(m)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    for path in (p, cut):
        assert mcap_settings(path) == {"rate_hz": "1000", "method": "black-box"}
    assert mcap_settings(tmp_path / "x.log") == {}
