"""The two-process bench on SocketCAN ``vcan0``: ``bench run -i socketcan -c vcan0``.

``bench run`` starts ``bench sim`` and ``bench control`` as processes on vcan0, runs a
two-period campaign, identifies, designs and closes the loop on the bumpy road. Lockstep clock
with a 2 s answer timeout: every tick waits for the controller's answer however slowly the UML
guest runs (with bench sim's default 50 ms, guest stalls made the plant move on without the
answer, an extra sample of delay that at 100 Hz once drove the closed loop unstable). At 100 Hz
the campaign is the same 25.9 s of plant time in 5x fewer ticks than at 500 Hz; offline and over
udp this gives active/passive RMS 0.209 (heave), 0.222 (pitch), 0.477 (roll), fit > 99 %.

Meanwhile this process sends frames with IDs no DBC message has (standard and extended) onto
vcan0: every node subscribes only to its own receive IDs with kernel filters
(``bridge.bus.subscribe``), so no node's codec may count a single unknown ID, and the controller
never sees a message it does not receive per the DBC (PLANT_Result, its own frames).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest
from conftest import OpenBus

from bridge.bus import subscribe
from bridge.codec import Codec

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[2]
EXT = 0x8000_0000
# no message of either DBC profile has these IDs (0x18 extended: IMU_X's number, other format)
FOREIGN = (0x7FF, 0x555, 0x1D, 0x18 | EXT, 0x1ABCDEF | EXT)
# with the authenticated control plane on (the default) the plant's and the rig's tag frames too
CONTROLLER_RX = {"IMU_X", "IMU_Y", "IMU_Z", "BENCH_Command", "PLANT_Status", "AUTH_PLANT",
                 "AUTH_RIG"}


class ForeignTraffic:
    """A thread sending the FOREIGN IDs in turn every ``period_s`` s, and one counting them.

    The witness bus passes only the FOREIGN IDs (kernel filter) and is read while the bench
    runs, so its receive buffer never overflows.
    """

    def __init__(self, tx: can.BusABC, witness: can.BusABC, period_s: float = 0.02) -> None:
        self.tx, self.witness, self.period_s = tx, witness, period_s
        subscribe(witness, FOREIGN)
        self.sent = self.seen = 0
        self._stop, self._done = threading.Event(), threading.Event()
        self._threads = [threading.Thread(target=self._send, daemon=True),
                         threading.Thread(target=self._count, daemon=True)]

    def __enter__(self) -> ForeignTraffic:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._threads[0].join(5)
        self._done.set()  # the sender is done: the counter drains what is left, then stops
        self._threads[1].join(5)

    def _send(self) -> None:
        i = 0
        while not self._stop.wait(self.period_s):
            key = FOREIGN[i % len(FOREIGN)]
            try:
                self.tx.send(can.Message(arbitration_id=key & 0x1FFF_FFFF,
                                         is_extended_id=bool(key & EXT),
                                         data=bytes([i & 0xFF]) * 8))
                self.sent += 1
            except can.CanError:  # a full queue under load: the next one goes
                pass
            i += 1

    def _count(self) -> None:
        while True:
            msg = self.witness.recv(0.2)
            if msg is not None:
                self.seen += 1
            elif self._done.is_set():
                return


def _run_timed(argv: list[str], timeout: float) -> tuple[subprocess.CompletedProcess[str], str]:
    """Run ``argv``; also return its stderr lines prefixed with the seconds since the start."""
    t0 = time.monotonic()
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    lines: list[str] = []
    chunks: list[str] = []

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(f"{time.monotonic() - t0:7.1f} {line.rstrip()}")

    def read_stdout() -> None:
        assert proc.stdout is not None
        chunks.append(proc.stdout.read())

    readers = [threading.Thread(target=f, daemon=True) for f in (read_stderr, read_stdout)]
    for reader in readers:
        reader.start()
    try:
        proc.wait(timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    for reader in readers:
        reader.join(5)
    text = "\n".join(lines)
    return subprocess.CompletedProcess(argv, proc.returncode, "".join(chunks), text), text


@pytest.mark.timeout(900)  # ~1.5-4 min inside UML on a loaded 2-core host
def test_bench_run_campaign_and_closed_loop_on_vcan0(open_bus: OpenBus, tmp_path: Path) -> None:
    out = tmp_path / "run"
    t0 = time.monotonic()
    with ForeignTraffic(open_bus("vcan0"), open_bus("vcan0")) as foreign:
        proc, timeline = _run_timed(
            [sys.executable, "-m", "tools.cli", "run", "-i", "socketcan", "-c", "vcan0",
             "--rate", "100", "--clock", "lockstep", "--lockstep-timeout", "2",
             "--campaign-periods", "2", "--roads", "bumpy", "--no-realtime",
             "--start-timeout", "300", "--out", str(out), "--json", "-"], timeout=800)
    wall = time.monotonic() - t0
    print(f"bench run on vcan0: {wall:.1f} s wall; its stderr, timed:\n{timeline}",
          file=sys.stderr)
    assert proc.returncode == 0, proc.stderr[-3000:]
    s = json.loads(proc.stdout)
    assert s["bus"]["channel"] == "vcan0" and "socketcan" in s["bus"]["interface"].lower()
    # the campaign ran and identified the vehicle
    assert s["campaign_s"] == pytest.approx(25.88, abs=0.05)
    assert len(s["identification"]["fit_percent"]) == 3
    assert min(s["identification"]["fit_percent"]) > 90.0
    # the closed loop ran: the controller's forces cut the body acceleration
    bumpy = s["roads"]["bumpy"]
    assert max(bumpy["passive"]["peak_force_n"]) == 0.0
    assert max(bumpy["active"]["peak_force_n"]) > 0.0
    timeouts = s["deadline_misses"]["lockstep_timeouts"]
    print("active/passive RMS: " + ", ".join(
        f"{k} {bumpy['active'][k] / bumpy['passive'][k]:.3f}"
        for k in ("rms_zddot_m", "rms_thetaddot", "rms_phiddot"))
        + f"; fit {s['identification']['fit_percent']}; lockstep timeouts {timeouts}",
        file=sys.stderr)
    for key in ("rms_zddot_m", "rms_thetaddot", "rms_phiddot"):
        assert bumpy["active"][key] < 0.6 * bumpy["passive"][key], (key, timeouts)
    # nothing lost or corrupted on the way
    for node in ("plant", "controller"):
        frames = s["frames"][node]
        assert frames["received"], node
        assert set(frames["e2e_errors"].values()) == {0}, (node, frames["e2e_errors"])
        assert frames["lost"] == {}, node
    # kernel filters: the foreign frames were on vcan0, yet no node saw one
    assert foreign.sent > 100 and foreign.seen == foreign.sent
    for name in ("plant.json", "controller.json"):
        stats = json.loads((out / name).read_text())
        assert stats["verdicts"]["unknown_ids"] == 0, name
    ctrl = json.loads((out / "controller.json").read_text())
    assert set(ctrl["frames"]["received"]) == CONTROLLER_RX
    codec = Codec(node="PLANT")
    plant = json.loads((out / "plant.json").read_text())
    assert set(plant["frames"]["received"]) <= {
        n for n, sp in codec.specs.items() if "PLANT" in sp.receivers}
