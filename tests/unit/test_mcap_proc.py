"""ProcessLog: a node's MCAP written by a child process, the same records as McapLogger."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader

from bridge.mcap_log import McapLogger
from bridge.mcap_proc import McapWriterError, ProcessLog
from bridge.mcap_records import FRAMES_TOPIC

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures" / "real-logs"
VENDOR = ("logfile.asc", "logfile_errorframes.asc", "test_CanFdMessage64.blf",
          "test_CanMessage.blf", "test_CanMessage_V2_1.trc")


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with path.open("rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None, f"{path} has no summary: not finished"
        return [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages()]


def _feed(log: McapLogger | ProcessLog, frames: list[can.Message]) -> None:
    log.metadata("node", {"rate_hz": 500})
    log.log_event("config", t_ns=1, bus="x")
    for i, msg in enumerate(frames):
        if i % 2:
            log.log_frame(msg, "rx", "ok" if i % 3 else None)
        else:
            log.log_tx(msg)
        if i % 50 == 0:
            log.log_record("/plant/truth", {"tick": i, "x": [0.1 * i, -2.5e-7]}, t_ns=1000 + i)
    log.attach("model.npz", b"\x00\x01binary", "application/x-npz")


@pytest.mark.parametrize("name", VENDOR)
def test_same_messages_as_the_in_process_logger(tmp_path: Path, name: str) -> None:
    frames = list(can.LogReader(str(FIXTURES / name)))
    assert frames
    direct = McapLogger(tmp_path / "direct.mcap", flush_interval=None)
    _feed(direct, frames)
    direct.close()
    proc = ProcessLog(tmp_path / "proc.mcap", batch_s=0.001)
    _feed(proc, frames)
    proc.close()
    got, want = _messages(tmp_path / "proc.mcap"), _messages(tmp_path / "direct.mcap")
    # events carry their own t_ns; everything else (order included) is the same
    assert got == want
    assert sum(1 for t, _, _ in got if t == FRAMES_TOPIC) == len(frames)
    assert proc.sent == len(frames) + len(frames) // 50 + (len(frames) % 50 > 0) + 3


def test_a_caller_pumped_log_hands_over_as_it_goes(tmp_path: Path) -> None:
    """pump="caller": no thread; each pump() hands over what is queued, close() the rest, and
    the file holds what the threaded log writes."""
    frames = list(can.LogReader(str(FIXTURES / "logfile.asc")))
    threaded = ProcessLog(tmp_path / "t.mcap")
    for msg in frames[:10]:
        threaded.log_tx(msg)
    threaded.close()
    log = ProcessLog(tmp_path / "c.mcap", pump="caller")
    assert log._thread is None
    log.metadata("node", {"rate_hz": 500})
    log.pump()
    assert log.sent == 1 and log.backlog == 0  # handed over at the call, not later
    for msg in frames[:10]:
        log.log_tx(msg)
    time.sleep(0.05)
    assert log.sent == 1 and log.backlog == 10  # nobody pumps behind the caller's back
    log.pump()
    assert log.sent == 11
    log.close()
    log.close()  # idempotent
    caller = [(t, d) for t, _, d in _messages(tmp_path / "c.mcap")]
    assert len(caller) == 10  # the metadata is a record, not a message
    assert caller == [(t, d) for t, _, d in _messages(tmp_path / "t.mcap")]
    with pytest.raises(ValueError, match="pump='both'"):
        ProcessLog(tmp_path / "x.mcap", pump="both")


def test_a_caller_pumped_log_sees_its_writer_die(tmp_path: Path) -> None:
    log = ProcessLog(tmp_path / "cd.mcap", pump="caller")
    os.kill(log._proc.pid, signal.SIGKILL)
    log._proc.wait()
    msg = can.Message(timestamp=1.0, arbitration_id=0x10, data=b"\x01" * 8)
    deadline = time.monotonic() + 30.0  # a hang guard, not a timing assertion
    while log.failed is None and time.monotonic() < deadline:
        log.log_tx(msg)
        log.throttle(high=0, low=0)  # pumps while it waits
    assert log.failed is not None and "killed by signal 9" in log.failed
    with pytest.raises(McapWriterError):
        log.close()


def test_decoded_topics_come_from_the_writer(tmp_path: Path) -> None:
    from bridge.dbc import load_database

    db = load_database()
    m = db.get_message_by_name("ACT_FL")
    data = m.encode({s.name: 0 for s in m.signals})
    msg = can.Message(timestamp=12.5, arbitration_id=m.frame_id, data=data, is_extended_id=False)
    log = ProcessLog(tmp_path / "d.mcap", decoded=True)
    log.log_frame(msg, "rx")
    log.close()
    topics = [t for t, _, _ in _messages(tmp_path / "d.mcap")]
    assert topics == [FRAMES_TOPIC, "/can/decoded/ACT_FL"]


def test_bad_path_fails_in_the_caller(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nowhere"):
        ProcessLog(tmp_path / "nowhere" / "x.mcap")
    with pytest.raises(ValueError, match="batch_s"):
        ProcessLog(tmp_path / "x.mcap", batch_s=0)


def test_a_killed_writer_is_reported_at_close(tmp_path: Path) -> None:
    log = ProcessLog(tmp_path / "k.mcap")
    os.kill(log._proc.pid, signal.SIGKILL)
    log._proc.wait()
    msg = can.Message(timestamp=1.0, arbitration_id=0x10, data=b"\x01")
    for _ in range(100):
        log.log_tx(msg)
    with pytest.raises(McapWriterError, match=r"k\.mcap failed .*incomplete"):
        log.close()


def test_a_dead_writer_never_blocks_the_throttle(tmp_path: Path) -> None:
    """A lockstep loop throttled on a dead writer's backlog waited for ever: the backlog of a
    failed writer is dropped (counted) and :attr:`failed` says why."""
    log = ProcessLog(tmp_path / "dead.mcap", batch_s=0.001)
    os.kill(log._proc.pid, signal.SIGKILL)
    log._proc.wait()
    msg = can.Message(timestamp=1.0, arbitration_id=0x10, data=b"\x01" * 8)
    deadline = time.monotonic() + 30.0  # a hang guard, not a timing assertion
    while log.failed is None and time.monotonic() < deadline:
        for _ in range(500):
            log.log_tx(msg)
        log.throttle(high=100, low=10)
    assert log.failed is not None and "killed by signal 9" in log.failed
    for _ in range(5000):
        log.log_tx(msg)
    log.throttle(high=100, low=10)  # returns: nothing waits for a dead writer
    with pytest.raises(McapWriterError):
        log.close()
    assert log.backlog == 0 and log.dropped > 0


def test_node_killed_by_sigkill_leaves_a_finished_file(tmp_path: Path) -> None:
    """The writer outlives its node: everything that reached the pipe is in a finished MCAP."""
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import os, signal, time, can
        from bridge.mcap_proc import ProcessLog
        log = ProcessLog({str(path)!r})
        for i in range(5000):
            log.log_tx(can.Message(timestamp=i * 1e-3, arbitration_id=0x100, data=bytes(8)))
        while log.sent < 5000:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    deadline = time.monotonic() + 60
    while True:  # the orphaned writer finishes the file on end of input
        try:
            msgs = _messages(path)
            break
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    assert len(msgs) == 5000
    assert json.loads(msgs[-1][2])["t_ns"] == 4_999_000_000


def test_the_writer_flushes_while_the_node_is_quiet(tmp_path: Path) -> None:
    """Records then silence: the writer's flush thread writes the open chunk all the same."""
    from bridge.logs import read_mcap_tolerant

    path = tmp_path / "quiet.mcap"
    log = ProcessLog(path, flush_s=0.2)
    try:
        for i in range(300):
            log.log_tx(can.Message(timestamp=i * 1e-3, arbitration_id=0x100, data=bytes(8)))
        deadline = time.monotonic() + 30
        frames = 0
        while frames < 300 and time.monotonic() < deadline:
            time.sleep(0.1)  # nothing more is sent: only the idle flush can write the chunk
            frames = sum(t == FRAMES_TOPIC for t, _, _ in read_mcap_tolerant(path))
        assert frames == 300
    finally:
        log.close()


def test_a_bad_item_in_a_batch_costs_only_itself(tmp_path: Path) -> None:
    """The writer's batch path keeps order across frames and other items, and reports a bad
    item without dropping its neighbours."""
    from bridge.mcap_proc import _frame
    from bridge.mcap_writer import _apply_batch

    frames = list(can.LogReader(str(FIXTURES / "logfile.asc")))[:6]
    ops = [_frame(frames[0], "tx", None), _frame(frames[1], "rx", "ok"),
           ("r", "/plant/truth", {"tick": 1.0}, 5), ("r", "no-slash", {"x": 1.0}, 6),
           ("?", 1), _frame(frames[2], "rx", None), ("e", "marker", 7, {}),
           _frame(frames[3], "tx", None)]
    for fast in (True, False):
        path = tmp_path / f"batch-{fast}.mcap"
        with McapLogger(path, flush_interval=None) as log:
            errors = _apply_batch(log, ops, fast=fast)
        assert [type(e) for e in errors] == [ValueError, ValueError], fast
        with path.open("rb") as fh:  # file order, not time order
            topics = [ch.topic for _, ch, _ in make_reader(fh).iter_messages(
                log_time_order=False)]
        assert topics == [FRAMES_TOPIC, FRAMES_TOPIC, "/plant/truth", FRAMES_TOPIC, "/events",
                          FRAMES_TOPIC], fast
        if fast:
            first = _messages(path)
        else:
            assert _messages(path) == first  # the fast path writes the same bytes


def test_a_busy_logger_writes_its_chunks_in_its_own_thread(tmp_path: Path) -> None:
    """While messages flow the background thread writes no chunk (its allocations fragmented
    glibc's arenas); once the logger goes quiet it writes the last one."""
    from bridge.logs import read_mcap_tolerant

    path = tmp_path / "busy.mcap"
    with McapLogger(path, flush_interval=0.4, chunk_size=64 << 20) as log:
        t_end = time.monotonic() + 3.0
        n = 0
        while time.monotonic() < t_end:
            log.log_tx(can.Message(timestamp=n * 1e-3, arbitration_id=0x100, data=bytes(8)))
            n += 1
            time.sleep(0.002)
        busy, idle = log.busy_flushes, log.idle_flushes
        deadline = time.monotonic() + 10
        while log.idle_flushes == idle and time.monotonic() < deadline:
            time.sleep(0.05)
        assert log.idle_flushes == idle + 1
        assert sum(t == FRAMES_TOPIC for t, _, _ in read_mcap_tolerant(path)) == n
    assert busy >= 5  # 3 s of messages, a chunk due every 0.3 s
    assert idle == 0


def test_heap_trimmer_trims_at_most_every_period() -> None:
    from bridge.heaptrim import HeapTrimmer

    now = [0.0]
    trimmer = HeapTrimmer(every_s=10.0, clock=lambda: now[0])
    done = []
    for k in range(100):
        now[0] = k * 0.5
        done.append(trimmer.poll())
    if not trimmer.available:
        pytest.skip("no malloc_trim in this C library (not glibc)")
    assert [k for k, d in enumerate(done) if d] == [20, 40, 60, 80]
    assert trimmer.trims == 4 and trimmer.total_s > 0
    with pytest.raises(ValueError, match="every_s"):
        HeapTrimmer(every_s=0)
