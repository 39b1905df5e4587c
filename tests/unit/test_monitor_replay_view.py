"""What ``bench monitor`` and ``bench replay`` show: timeouts judged at the time up to which
frames were read, full names and choice names at 80 columns, replay progress, and the replay's
summary after Ctrl-C."""

from __future__ import annotations

import _thread
import signal
import threading
import time
from pathlib import Path

import can
import pytest
from rich.console import Console

from bridge.codec import Codec
from bridge.replay import ReplayProgress
from tools.cli import main
from tools.cmd_monitor import MonitorState, build_table
from tools.cmd_replay import ProgressView

T0 = 5000.0


def _fed_state(seconds: float = 1.0) -> MonitorState:
    """A monitor fed 500 Hz IMU_X and ACT_FL frames (Mode active) for ``seconds``."""
    plant, ctrl = Codec(node="PLANT"), Codec(node="CONTROLLER")
    state = MonitorState(Codec(), bitrate=1_000_000)
    state.codec.start(T0)
    for k in range(int(seconds * 500)):
        for m in (plant.encode("IMU_X", {"Seq": k % 256, "AccelX": 0.5, "RollRate": 0.0}),
                  ctrl.encode("ACT_FL", {"ReplySeq": k % 256, "Force": 12.5, "Mode": 1})):
            m.timestamp = T0 + 0.002 * k
            state.feed(m)
    return state


def test_a_monitor_behind_the_bus_flags_no_timeout_and_says_it_is_behind() -> None:
    state = _fed_state()
    wall = T0 + 3.0  # the frames read so far are 2 s old: the queue is not empty
    now = state.judge_time()
    assert now == pytest.approx(T0 + 0.998)
    rows = {r["name"]: r for r in state.rows(now)}
    assert not rows["IMU_X"]["timed_out"] and rows["IMU_X"]["rate_hz"] == pytest.approx(500, 1)
    assert state.behind_s(wall) == pytest.approx(2.002)
    text = _render(build_table(state, now, state.behind_s(wall)), 120)
    assert "behind 2.0 s" in text
    # judged on the wall clock (what the monitor did), both would be flagged
    assert {r["name"] for r in state.rows(wall) if r["timed_out"]} == {"IMU_X", "ACT_FL"}


def test_a_drained_queue_judges_at_the_drain_and_a_silent_bus_times_out() -> None:
    state = _fed_state()
    state.drained(T0 + 1.0)
    assert state.judge_time() == T0 + 1.0 and state.behind_s(T0 + 1.5) == 0.0
    assert not any(r["timed_out"] for r in state.rows(state.judge_time()))
    state.drained(T0 + 1.2)  # 0.2 s of nothing: the bus went quiet
    late = {r["name"] for r in state.rows(state.judge_time()) if r["timed_out"]}
    assert late == {"IMU_X", "ACT_FL"}


def _render(table: object, width: int) -> str:
    console = Console(width=width, record=True, color_system=None)
    console.print(table)
    return console.export_text()


def test_at_80_columns_names_are_whole_and_choices_are_named() -> None:
    state = _fed_state(0.1)
    state.drained(T0 + 0.1)
    text = _render(build_table(state, state.judge_time()), 80)
    assert max(len(line) for line in text.splitlines()) <= 80
    names = Codec().message_names()
    assert all(any(line.startswith(f"│{n} ") for line in text.splitlines()) for n in names)
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("│ACT_FL "))
    act = " ".join(lines[at:at + 2])  # the row wraps onto a second line
    assert "ReplySeq=49" in act and "Mode=active" in act and "Mode=1" not in act
    assert "..." not in text and "…" not in text


def test_progress_view_prints_where_the_replay_is(capsys: pytest.CaptureFixture[str]) -> None:
    p = ReplayProgress(total=1000, span_s=10.0)
    view = ProgressView(p, Console(force_terminal=False), every_s=0.05).start()
    p.sent, p.offset_s = 250, 2.5
    time.sleep(0.3)
    view.stop()
    assert "bench replay: sent 250 of 1000 frames, 2.5 of 10.0 s of log" in capsys.readouterr().err


def test_replay_stopped_by_ctrl_c_prints_its_summary(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "slow.log"
    with can.Logger(str(log)) as out:  # 100 frames over 10 s
        for k in range(100):
            out.on_message_received(can.Message(timestamp=100 + 0.1 * k, arbitration_id=0x123,
                                                data=bytes([k]), is_extended_id=False))
    timer = threading.Timer(1.0, _thread.interrupt_main)
    # Ctrl-C as in a fresh bench process (an in-process node test may have left its handler)
    old_handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with can.Bus(interface="virtual", channel="replay-ctrl-c") as rx:
            timer.start()
            t0 = time.monotonic()
            rc = main(["replay", str(log), "-i", "virtual", "-c", "replay-ctrl-c",
                       "--no-progress"])
            took = time.monotonic() - t0
            got = 0
            while rx.recv(0.0) is not None:
                got += 1
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, old_handler)
    out = capsys.readouterr().out
    assert rc == 130 and took < 9.0, out
    assert "replaying" in out and "onto virtual replay-ctrl-c" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("interrupted: sent"))
    sent = int(line.split("sent ")[1].split(" of ")[0])
    assert 0 < sent < 100 and sent == got and "of 100 frames" in line and "timing error" in line


def test_load_meter_counts_each_kind_exactly_then_at_its_mean() -> None:
    from bridge.busload import BusLoadMeter, frame_bits

    plant = Codec(node="PLANT")
    frames = []
    for k in range(400):  # the data (and so the stuffing) change every frame
        m = plant.encode("IMU_X", {"Seq": k % 256, "AccelX": 0.37 * k - 70.0, "RollRate": 0.0})
        m.timestamp = T0 + 0.002 * k
        frames.append(m)
    exact, sampled = BusLoadMeter(exact_frames=None), BusLoadMeter(exact_frames=32)
    for m in frames:
        exact.add(m)
        sampled.add(m)
    first = [frame_bits(m).time_s(1e6) for m in frames[:32]]
    assert sampled.duration_s(frames[-1]) == pytest.approx(sum(first) / 32)
    now = frames[-1].timestamp
    assert sampled.load(now) == pytest.approx(exact.load(now), rel=0.01)
