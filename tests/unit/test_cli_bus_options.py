"""python-can's bus options on every bus command: ``--version``, ``--bus-kwargs``,
``--timing``, ``--port``, the virtual bus refused where it cannot reach anyone, the bus on one
line."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

from bridge.bus_args import (
    add_bus_arguments,
    bus_from_args,
    bus_kwargs_from_args,
    parse_timing,
)
from tools.cli import main
from tools.runfiles import BusInfo, bus_description

ROOT = Path(__file__).resolve().parents[2]
BENCH = [sys.executable, "-m", "tools.cli"]


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    return p.parse_args(list(argv))


def test_version_names_the_bench_and_python_can(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("bench ") and f"python-can {can.__version__}" in out
    proc = subprocess.run([*BENCH, "--version"], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert proc.returncode == 0 and proc.stdout == out
    from tools.cli import build_parser

    with pytest.raises(SystemExit) as stop:  # the same through argparse (bench --version sim)
        build_parser().parse_args(["--version", "sim"])
    assert stop.value.code == 0 and capsys.readouterr().out == out


def test_bus_kwargs_are_cast_as_python_can_casts_them() -> None:
    kw = bus_kwargs_from_args(_args("--bus-kwargs", "app_name=MyCanApp", "serial=1234",
                                    "receive_own_messages=True", "--data-bitrate", "2000000"))
    assert kw == {"app_name": "MyCanApp", "serial": 1234, "receive_own_messages": True,
                  "data_bitrate": 2_000_000}
    with pytest.raises(ValueError, match="--bus-kwargs 'x'"):
        bus_kwargs_from_args(_args("--bus-kwargs", "x"))


def test_timing_builds_python_can_bit_timings() -> None:
    t = parse_timing(["f_clock=8000000", "brp=1", "tseg1=5", "tseg2=2", "sjw=1"])
    assert isinstance(t, can.BitTiming) and t.bitrate == 1_000_000
    fd = parse_timing(["f_clock=80000000", "nom_brp=1", "nom_tseg1=119", "nom_tseg2=40",
                       "nom_sjw=40", "data_brp=1", "data_tseg1=29", "data_tseg2=10",
                       "data_sjw=10"])
    assert isinstance(fd, can.BitTimingFd)
    assert (fd.nom_bitrate, fd.data_bitrate) == (500_000, 2_000_000)
    with pytest.raises(ValueError, match="unknown"):
        parse_timing(["f_clock=8000000", "brp=1", "tseg1=5", "tseg2=2", "sjw=1", "bogus=1"])


def test_bus_kwargs_reach_the_bus_and_the_bus_prints_on_one_line() -> None:
    args = _args("-i", "virtual", "-c", "opts", "--bus-kwargs", "receive_own_messages=True")
    with bus_from_args(args) as bus:
        bus.send(can.Message(arbitration_id=0x10, data=b"\x01"))
        assert bus.recv(1.0) is not None  # its own frame back: the kwarg reached can.Bus
        info = bus_description(bus)
    assert info == {"interface": "virtual", "channel": "opts"} and str(info) == "virtual opts"
    udp = BusInfo(interface="udp_multicast", channel="239.74.163.2", port=43113)
    assert str(udp) == "udp_multicast 239.74.163.2:43113"


def test_a_wrapped_bus_is_described_by_the_bus_inside() -> None:
    from bridge.bus import NodeBus
    from bridge.faults import FaultyBus
    from bridge.guardbus import GuardBus

    with can.Bus(interface="virtual", channel="wrapped") as bus:
        for outer in (NodeBus(bus), GuardBus(NodeBus(bus), "PLANT", None),
                      GuardBus(NodeBus(FaultyBus(bus, "")), "PLANT", None)):
            assert str(bus_description(outer)) == "virtual wrapped", type(outer)


def test_the_bench_program_refuses_the_virtual_bus_in_one_line(tmp_path: Path) -> None:
    for argv in (["sim", "-i", "virtual", "--duration", "1"],
                 ["replay", str(ROOT / "tests" / "fixtures" / "real-logs" / "logfile.asc"),
                  "-i", "virtual"]):
        proc = subprocess.run([*BENCH, *argv], capture_output=True, text=True, cwd=ROOT,
                              timeout=120)
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1, proc.stderr
        assert "virtual bus does not cross processes" in lines[0]
        assert f"bench {argv[0]} is alone in its process" in lines[0]
    env_proc = subprocess.run([*BENCH, "monitor", "--once"], capture_output=True, text=True,
                              cwd=ROOT, timeout=120,
                              env={**os.environ, "CAN_INTERFACE": "virtual"})
    assert env_proc.returncode == 2 and "CAN_INTERFACE" in env_proc.stderr


@pytest.mark.bus
def test_monitor_takes_port_and_prints_the_bus() -> None:
    proc = subprocess.run([str(ROOT / "scripts" / "hostlocal"), *BENCH, "monitor", "-i",
                           "udp_multicast", "--port", "43219", "--once", "--duration", "0.3"],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "listening on udp_multicast 239.74.163.2:43219" in proc.stderr


def test_bench_run_hands_every_bus_option_to_its_nodes() -> None:
    from tools.cli import build_parser
    from tools.cmd_run import _common_args

    argv = ["run", "-i", "pcan", "-c", "PCAN_USBBUS1", "-b", "500000", "--fd",
            "--data-bitrate", "2000000", "--timing", "f_clock=80000000", "nom_brp=1",
            "--bus-kwargs", "app_name=Bench", "serial=7"]
    args = build_parser("run").parse_args(argv)
    node = build_parser("sim").parse_args(["sim", *_common_args(args)])
    for name in ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing",
                 "bus_kwargs"):
        assert getattr(node, name) == getattr(args, name), name


def test_python_can_config_file_fills_what_is_not_given(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """~/.canrc (HOME moved to a temporary folder) names the interface, channel and bitrates."""
    from bridge.bus_args import resolved_config

    monkeypatch.setenv("HOME", str(tmp_path))
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = from_file\n"
                                     "bitrate = 500000\ndata_bitrate = 4000000\n")
    config = resolved_config(_args())
    assert (config["interface"], config["channel"]) == ("virtual", "from_file")
    assert (config["bitrate"], config["data_bitrate"]) == (500_000, 4_000_000)
    with bus_from_args(_args()) as bus:
        assert str(bus_description(bus)) == "virtual from_file"
    assert resolved_config(_args("-b", "250000"))["bitrate"] == 250_000  # options win
