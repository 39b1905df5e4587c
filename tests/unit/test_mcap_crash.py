"""A writer killed by SIGKILL leaves an MCAP file that reads back up to ~flush_interval ago."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mcap.reader import make_reader

from bridge.logs import LogReadReport, iter_frames, read_mcap_tolerant

ROOT = Path(__file__).resolve().parents[2]

CHILD = r"""
import sys, time
import can
from bridge.mcap_log import McapLogger
# a chunk far larger than 2 s of data: only the timed flush writes anything before the kill
log = McapLogger(sys.argv[1], flush_interval=0.5, chunk_size=8 * 1024 * 1024)
log.log_event("phase", phase="start")
print("ready", flush=True)
seq = 0
while True:
    now = time.time()
    log.on_message_received(can.Message(timestamp=now, arbitration_id=0x100,
                                        data=seq.to_bytes(4, "little")))
    log.log_record("/sim/truth", {"seq": float(seq)}, t_ns=time.time_ns())
    seq += 1
    time.sleep(0.001)
"""


def test_sigkilled_writer_keeps_everything_older_than_one_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True,
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(2.0)
    killed_at = time.time()
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)

    rep = LogReadReport(str(path), ".mcap")
    frames = list(iter_frames(path, tolerant=True, report=rep))
    assert not rep.complete  # no footer: the writer never finished
    seqs = [int.from_bytes(m.data, "little") for m in frames]
    assert seqs == list(range(len(seqs)))  # nothing lost or reordered before the cut
    assert len(seqs) > 500  # ~2 s at <= 1 kHz, minus the last second at most
    assert frames[-1].timestamp >= killed_at - 1.0, (killed_at - frames[-1].timestamp)

    topics: dict[str, int] = {}
    for topic, _t, data in read_mcap_tolerant(path):
        topics[topic] = topics.get(topic, 0) + 1
        json.loads(data)
    assert topics["/events"] == 1 and topics["/sim/truth"] >= len(seqs) - 1


def test_truncated_or_damaged_mcap_reads_what_it_can(tmp_path: Path) -> None:
    import can

    from bridge.mcap_log import McapLogger

    path = tmp_path / "full.mcap"
    with McapLogger(path, chunk_size=2048) as log:
        for k in range(300):
            log.on_message_received(can.Message(timestamp=k * 0.01, arbitration_id=k % 0x7FF,
                                                data=k.to_bytes(2, "little")))
    data = path.read_bytes()
    full = list(iter_frames(path))
    assert len(full) == 300

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    rep = LogReadReport(str(cut), ".mcap")
    part = list(iter_frames(cut, tolerant=True, report=rep))
    assert 0 < len(part) < 300 and not rep.complete
    assert rep.stopped_at is not None and 0 < rep.stopped_at <= len(data) // 2
    assert [bytes(m.data) for m in part] == [bytes(m.data) for m in full[: len(part)]]
    assert "truncated" in (rep.error or "")

    bad = bytearray(data)
    with path.open("rb") as fh:  # inside the middle chunk's records (the schemas come first)
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunks = sorted(c.chunk_start_offset for c in summary.chunk_indexes)
    mid = chunks[len(chunks) // 2] + 40
    bad[mid : mid + 64] = bytes(64)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(bad))
    rep2 = LogReadReport(str(damaged), ".mcap")
    got = list(iter_frames(damaged, tolerant=True, report=rep2))
    assert not rep2.complete and rep2.stopped_at is not None and rep2.stopped_at <= mid
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in full[: len(got)]]
