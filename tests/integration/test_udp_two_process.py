"""Two processes on the host-local udp_multicast bus exchange frames without loss at 1 kHz.

The child process is the PLANT: it sends 2000 IMU_X frames paced at 1 kHz and counts the ACT_FL
answers. This process is the CONTROLLER: it answers each IMU frame with ACT_FL carrying
``ReplySeq = Seq``. Both drop their own echoed frames with :class:`bridge.bus.NodeBus`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from bridge.bus import NodeBus, open_bus
from bridge.codec import Codec, Verdict

pytestmark = pytest.mark.realtime  # real-time nodes: run alone (make test)
N_FRAMES = 2000
PORT = 43000 + os.getpid() % 1000

CHILD = r"""
import json, sys, threading, time
from bridge.bus import NodeBus, open_bus
from bridge.codec import Codec

n, port = int(sys.argv[1]), int(sys.argv[2])
codec = Codec(node="PLANT")
bus = NodeBus.for_node(open_bus("udp_multicast", port=port), codec)
replies, verdicts, seq_ok = [0], {}, [0]
done = threading.Event()

def receive():
    while not done.is_set():
        msg = bus.recv(0.05)
        if msg is None:
            continue
        d = codec.decode(msg)
        verdicts[d.verdict.name] = verdicts.get(d.verdict.name, 0) + 1
        if d.name == "ACT_FL":
            if d.signals["ReplySeq"] == replies[0] % 256:
                seq_ok[0] += 1
            replies[0] += 1

rx = threading.Thread(target=receive, daemon=True)
rx.start()
print("ready", flush=True)
sys.stdin.readline()
t0 = time.perf_counter()
for i in range(n):
    target = t0 + i * 1e-3
    while (left := target - time.perf_counter()) > 0:
        if left > 3e-4:
            time.sleep(left - 2e-4)
    bus.send(codec.encode("IMU_X", {"Seq": i % 256, "AccelX": 0.001 * (i % 100), "RollRate": 0.0}))
elapsed = time.perf_counter() - t0
deadline = time.monotonic() + 3.0
while replies[0] < n and time.monotonic() < deadline:
    time.sleep(0.01)
done.set()
rx.join(1.0)
bus.shutdown()
print(json.dumps({"sent": n, "elapsed": elapsed, "replies": replies[0], "seq_ok": seq_ok[0],
                  "verdicts": verdicts, "dropped_own": bus.dropped_own}), flush=True)
"""


@pytest.mark.bus
def test_two_processes_exchange_frames_without_loss_at_1khz() -> None:
    codec = Codec(node="CONTROLLER")
    bus = NodeBus.for_node(open_bus("udp_multicast", port=PORT), codec)
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(N_FRAMES), str(PORT)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdin is not None and child.stdout is not None
    try:
        assert child.stdout.readline().strip() == "ready"
        child.stdin.write("go\n")
        child.stdin.flush()
        received, seqs, verdicts = 0, [], []
        deadline = time.monotonic() + 15.0
        while received < N_FRAMES and time.monotonic() < deadline:
            msg = bus.recv(0.5)
            if msg is None:
                continue
            d = codec.decode(msg)
            verdicts.append(d.verdict)
            if d.name != "IMU_X":
                continue
            received += 1
            seqs.append(int(d.signals["Seq"]))
            bus.send(
                codec.encode("ACT_FL", {"Force": 1.0, "Mode": 1, "ReplySeq": d.signals["Seq"]})
            )
        while bus.recv(0.2) is not None:  # drain: the last own echoes may still be in flight
            pass
        out, _ = child.communicate(timeout=20)
    finally:
        if child.poll() is None:
            child.kill()
        bus.shutdown()
    report = json.loads(out.strip().splitlines()[-1])
    assert child.returncode == 0
    assert received == N_FRAMES
    assert seqs == [i % 256 for i in range(N_FRAMES)]  # no loss, no reordering
    assert set(verdicts) == {Verdict.OK}
    assert codec.stats.messages["IMU_X"].lost == 0
    assert report["replies"] == N_FRAMES and report["seq_ok"] == N_FRAMES
    assert report["verdicts"] == {"OK": N_FRAMES}
    assert report["dropped_own"] == N_FRAMES  # the plant's own IMU_X echoes
    assert bus.dropped_own == N_FRAMES  # the controller's own ACT_FL echoes
    assert 1.9 < report["elapsed"] < 4.0  # it really was paced at ~1 kHz
