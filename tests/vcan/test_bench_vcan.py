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
import sys

import pytest
from vcan_helpers import VcanRun

from bridge.codec import Codec

pytestmark = pytest.mark.vcan

# with the authenticated control plane on (the default) the plant's and the rig's tag frames too
CONTROLLER_RX = {"IMU_X", "IMU_Y", "IMU_Z", "BENCH_Command", "PLANT_Status", "AUTH_PLANT",
                 "AUTH_RIG"}


@pytest.mark.timeout(900)  # ~1.5-4 min inside UML on a loaded 2-core host
def test_bench_run_campaign_and_closed_loop_on_vcan0(vcan_run: VcanRun) -> None:
    proc, out, foreign = vcan_run.proc, vcan_run.out, vcan_run.foreign
    print(f"bench run on vcan0: {vcan_run.wall_s:.1f} s wall; its stderr, timed:\n"
          f"{vcan_run.timeline}", file=sys.stderr)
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
