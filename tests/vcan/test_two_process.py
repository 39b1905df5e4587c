"""Two real processes exchange frames on vcan0 at 1 kHz each way, without loss or reordering."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from vcan_helpers import PEER, have_iface

pytestmark = pytest.mark.vcan

COUNT = 1000
RATE = 1000.0


def start_peer(send_id: int, recv_id: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, str(PEER), "--send-id", hex(send_id), "--recv-id", hex(recv_id),
         "--count", str(COUNT), "--rate", str(RATE)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )


def test_two_processes_exchange_1khz_without_loss() -> None:
    if not have_iface("vcan0"):
        pytest.skip("no vcan0")
    peers = [start_peer(0x101, 0x202), start_peer(0x202, 0x101)]
    try:
        for p in peers:
            assert p.stdout is not None and p.stdout.readline().strip() == "ready"
        for p in peers:  # both start sending at once
            assert p.stdin is not None
            p.stdin.write("go\n")
            p.stdin.flush()
        results = []
        for p in peers:
            out, _ = p.communicate(timeout=90)
            assert p.returncode == 0
            results.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for p in peers:
            if p.poll() is None:
                p.kill()
                p.wait()
    for r in results:
        assert r["received"] == list(range(COUNT)), "frames lost, duplicated or reordered"
        # paced at 1 kHz: about 1 s, longer when the host starves the UML guest
        assert 0.9 * COUNT / RATE <= r["send_duration"] < 30.0
