"""Safe states: the plant goes passive when the controller is killed, the controller zeroes its
forces and exits when the plant stops, and Ctrl-C on ``bench run`` leaves readable MCAP files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _ramps import fallback_at, held_by_the_rule, left_late, ramp_ticks
from mcap.reader import make_reader

from bridge.bus import NodeBus, open_bus
from bridge.codec import Codec
from sim.truth import FORCE_FIELDS

pytestmark = pytest.mark.realtime  # real-time nodes: run alone (make test)
ROOT = Path(__file__).resolve().parents[2]
BASE_PORT = 45200 + os.getpid() % 300


def _node(*argv: str, log: Path) -> subprocess.Popen[bytes]:
    fh = log.open("wb")
    return subprocess.Popen([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT, stdout=fh,
                            stderr=subprocess.STDOUT)


def _rig(port: int) -> tuple[NodeBus, Codec]:
    codec = Codec(node="RIG")
    return NodeBus.for_node(open_bus("udp_multicast", port=port), codec), codec


def _wait(bus: NodeBus, codec: Codec, pred, timeout: float) -> dict:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        msg = bus.recv(0.05)
        if msg is None:
            continue
        d = codec.decode(msg)
        if d.valid and pred(d):
            return d.signals
    raise AssertionError("timed out")


# the plant may take seconds longer than the controller to start (imports, a loaded host)
SLOW_PLANT = ("--plant-start-timeout", "60")


def _both_up(bus: NodeBus, codec: Codec, timeout: float) -> None:
    """The controller in closed loop (it is at once, from ``--model``) and the plant ticking:
    a command sent before the plant listens is lost."""
    _wait(bus, codec, lambda d: d.name == "CTRL_Status" and d.signals["Phase"] == 5, timeout)
    _wait(bus, codec, lambda d: d.name == "PLANT_Status", timeout)


def _events(path: Path) -> list[dict]:
    with path.open("rb") as fh:
        return [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(
            topics=["/events"])]


@pytest.mark.bus
def test_plant_goes_passive_within_3_cycles_when_controller_killed(tmp_path: Path,
                                                                   model: Path) -> None:
    port = BASE_PORT
    common = ["--port", str(port), "--realtime"]
    plant = _node("sim", *common, "--mcap", str(tmp_path / "plant.mcap"), log=tmp_path / "p.log")
    ctrl = _node("control", *common, "--model", str(model), "--no-progress", *SLOW_PLANT,
                 log=tmp_path / "c.log")
    bus, codec = _rig(port)
    try:
        _both_up(bus, codec, 20)
        bus.send(codec.encode("BENCH_Command", {"Command": 1, "RoadId": 3, "Speed": 10.0,
                                                "Duration": 30.0, "Seed": 0,
                                                "ControllerMode": 1}))
        time.sleep(1.5)
        t_kill = time.time()
        ctrl.send_signal(signal.SIGKILL)
        ctrl.wait(5)
        # statuses sent after the kill only (the rig's queue also holds older ones: idle before
        # the road started, with every actuator timed out)
        st = _wait(bus, codec, lambda d: d.name == "PLANT_Status" and d.timestamp > t_kill
                   and int(d.signals["FaultFlags"]) & 0x0F == 0x0F, 3)
        assert st["Mode"] == 2  # still running the road test, passive
        time.sleep(0.5)
    finally:
        plant.send_signal(signal.SIGINT)
        assert plant.wait(10) == 0
        bus.shutdown()
    events = _events(tmp_path / "plant.mcap")
    kinds = [e["kind"] for e in events]
    assert "road_test_start" in kinds and kinds[-1] == "plant_stop"
    start = kinds.index("road_test_start")
    timeouts = {e["actuator"] for e in events[start:] if e["kind"] == "actuator_timeout"}
    assert timeouts == {"FL", "FR", "RL", "RR"}
    with (tmp_path / "plant.mcap").open("rb") as fh:
        logged = [(m.log_time, json.loads(m.data)) for _, _, m in make_reader(fh).iter_messages(
            topics=["/plant/truth"])]
    road = [(t, r) for t, r in logged if r["mode"] == 2]
    forces = np.array([[r[f] for f in FORCE_FIELDS] for _, r in road])
    assert np.abs(forces[:500]).max() > 1.0  # the loop was active before the kill
    nonzero = np.flatnonzero(np.any(forces != 0.0, axis=1))
    assert nonzero[-1] < len(forces) - 100  # passive to the end
    # each actuator: its last command held at most 3 ticks (the fallback begins by the third
    # tick after the controller's last answer; a 4th when that sample left late: the rule),
    # then a linear ramp to zero in the ramp time
    for i in range(4):
        col = forces[:, i]
        zero = int(np.flatnonzero(col != 0.0)[-1]) + 1
        fb = fallback_at(col, zero)
        late = left_late([t for t, _ in road], [r["tick"] for _, r in road],
                         zero - fb.ramp + 1 - fb.held, 0.002)
        assert held_by_the_rule(fb, late, 0.002), (
            f"actuator {i}: stale force held {fb.held} ticks (its sample left "
            f"{late * 1e3:.2f} ms late)")
        if abs(fb.onset_force) > 1.0:
            assert fb.ramp == ramp_ticks(), f"actuator {i}: ramp of {fb.ramp} ticks"
        assert np.abs(np.diff(col[zero - fb.ramp:zero + 1])).max() <= (
            abs(fb.onset_force) / ramp_ticks() + 1e-6)  # no step on the way down


@pytest.mark.bus
def test_controller_goes_safe_and_exits_when_plant_stops(tmp_path: Path, model: Path) -> None:
    port = BASE_PORT + 1
    common = ["--port", str(port)]
    plant = _node("sim", *common, log=tmp_path / "p.log")
    ctrl = _node("control", *common, "--model", str(model), "--no-progress", *SLOW_PLANT,
                 "--plant-timeout", "1", "--mcap", str(tmp_path / "c.mcap"),
                 log=tmp_path / "c.log")
    bus, codec = _rig(port)
    try:
        _both_up(bus, codec, 20)
        time.sleep(0.5)
        plant.send_signal(signal.SIGKILL)
        plant.wait(5)
        t_kill, t_kill_wall = time.monotonic(), time.time()
        after: list[dict] = []
        flags = 0
        while ctrl.poll() is None and time.monotonic() - t_kill < 6:
            msg = bus.recv(0.05)
            if msg is None:
                continue
            d = codec.decode(msg)
            # by the frame's receive time (the kernel's), not when the rig got to it: frames
            # queued in the rig during the sleep above were sent before the kill
            if d.name == "ACT_FL" and d.valid and msg.timestamp > t_kill_wall + 0.05:
                after.append(d.signals)
            if d.name == "CTRL_Status" and d.valid:
                flags |= int(d.signals["FaultFlags"])
        assert ctrl.wait(5) == 3
    finally:
        for p in (plant, ctrl):
            if p.poll() is None:
                p.kill()
        bus.shutdown()
    assert after, "the controller must keep commanding (zero) after the plant stopped"
    assert all(s["Force"] == 0.0 and s["Mode"] == 0 for s in after)
    assert flags & 1  # IMU timeout announced
    assert "no IMU frame" in (tmp_path / "c.log").read_text()
    kinds = [e["kind"] for e in _events(tmp_path / "c.mcap")]
    assert "imu_timeout" in kinds and "plant_gone" in kinds


@pytest.mark.bus
def test_ctrl_c_on_bench_run_leaves_readable_mcap_files(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "run", "--campaign-periods", "2",
                             "--port", str(BASE_PORT + 2), "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    # Ctrl-C once the campaign runs (not during the children's imports: a loaded CI machine
    # can take many seconds to get there), then with a little of it recorded.
    log = out / "controller.log"
    deadline = time.monotonic() + 90.0
    while time.monotonic() < deadline and proc.poll() is None:
        if log.exists() and "phase exciting" in log.read_text(errors="replace"):
            break
        time.sleep(0.2)
    assert proc.poll() is None, "bench run ended before its campaign"
    assert "phase exciting" in log.read_text(errors="replace"), "no campaign within 90 s"
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    _, err = proc.communicate(timeout=40)
    assert proc.returncode == 130, err[-2000:]
    codes = json.loads((out / "summary.json").read_text())["exit_codes"]
    assert codes == {"plant": 0, "controller": 0}
    for name in ("plant.mcap", "controller.mcap"):
        with (out / name).open("rb") as fh:
            reader = make_reader(fh)
            assert reader.get_summary() is not None
            assert sum(1 for _ in reader.iter_messages(topics=["/can/frames"])) > 1000
    kinds = [e["kind"] for e in _events(out / "plant.mcap")]
    assert kinds[-1] == "plant_stop"
    ckinds = [e.get("phase") for e in _events(out / "controller.mcap") if e["kind"] == "phase"]
    assert ckinds[-1] == "stopped"


@pytest.mark.bus
def test_a_controller_stopped_for_2_s_comes_back_under_the_ramp(tmp_path: Path,
                                                                model: Path) -> None:
    """After a 2 s SIGSTOP the controller drains ~1,000 queued samples, whose ReplySeq walks
    through all 256 values: the modulo-256 lookalikes must not be applied (they were, from zero
    to +-5 kN in one tick); the forces come back only under the re-engagement ramp."""
    port = BASE_PORT + 3
    common = ["--port", str(port), "--realtime"]
    plant = _node("sim", *common, "--mcap", str(tmp_path / "plant.mcap"), "--stats",
                  str(tmp_path / "plant.json"), log=tmp_path / "p.log")
    ctrl = _node("control", *common, "--model", str(model), "--no-progress", *SLOW_PLANT,
                 log=tmp_path / "c.log")
    bus, codec = _rig(port)
    try:
        _both_up(bus, codec, 60)
        bus.send(codec.encode("BENCH_Command", {"Command": 1, "RoadId": 3, "Speed": 10.0,
                                                "Duration": 30.0, "Seed": 0,
                                                "ControllerMode": 1}))
        time.sleep(1.5)
        ctrl.send_signal(signal.SIGSTOP)
        time.sleep(2.0)
        ctrl.send_signal(signal.SIGCONT)
        time.sleep(2.0)
    finally:
        plant.send_signal(signal.SIGINT)
        assert plant.wait(10) == 0
        ctrl.kill()
        ctrl.wait(5)
        bus.shutdown()
    with (tmp_path / "plant.mcap").open("rb") as fh:
        rows = [json.loads(m.data) for _, _, m in make_reader(fh).iter_messages(
            topics=["/plant/truth"])]
    road = [r for r in rows if r["mode"] == 2]
    assert [r["tick"] for r in road] == list(range(len(road)))  # one row a tick
    forces = np.array([[r[f] for f in FORCE_FIELDS] for r in road])
    zero = np.flatnonzero(np.all(forces == 0.0, axis=1)[100:]) + 100
    assert len(zero) > 500, "no fallback during the stall"  # ~1,000 ticks at zero
    assert np.abs(forces[int(zero[-1]) + 1:]).max() > 100.0  # and back after it
    steps = np.abs(np.diff(forces, axis=0))
    assert steps.max() <= 500.0 + 1e-6, f"a force step of {steps.max():.0f} N"
    # every re-engagement (a controller on a loaded host may lag and fall back again while it
    # catches up) opens under the envelope: |F| at most 250 N more each tick than the force it
    # had when it came back (zero after a whole ramp down, more when it came back during one)
    n = ramp_ticks()
    opening = 5000.0 / n * np.arange(1, n + 1)
    recovered = [e for e in _events(tmp_path / "plant.mcap")
                 if e["kind"] == "actuator_recovered" and e["mode"] == "road_test"
                 and e["tick"] > 100]
    assert {e["actuator"] for e in recovered} == {"FL", "FR", "RL", "RR"}
    for e in recovered:
        i = ["FL", "FR", "RL", "RR"].index(e["actuator"])
        got = np.abs(forces[e["tick"]:e["tick"] + n, i])
        envelope = abs(forces[e["tick"] - 1, i]) + opening
        assert np.all(got <= envelope[:len(got)] + 1e-6), (e, got, envelope[:len(got)])
    rec = json.loads((tmp_path / "plant.json").read_text())["integrity"][-1]
    assert rec["stale_answers"] > 256, rec  # the drained queue, counted and not applied
