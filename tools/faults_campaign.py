"""The ``bench faults`` campaign: the closed loop over CAN under one fault per case.

Each case starts a fresh plant (``bench sim``) and controller (``bench control --model``: a
saved model, so no identification campaign per case) on their own udp port at 500 Hz, both
logging MCAP and stats. The rig (this process) commands one active road test
(ISO class C, 10 m/s, seed fixed: the same road every case; the baseline also a passive one),
does the case's action (kill a node, run a rogue sender) and stops both with SIGINT. The
figures and verdicts are computed by :mod:`tools.faults_figures` from the stats and MCAP files.

Faults on IMU frames are injected on the controller's receive side (``direction=rx``, IDs
0x18-0x1A), so every frame the injector lets through reached the node and must be in its log.
Clock: lockstep (the plant ticks on the answer, at most 30 ms wait), so the figures do not
depend on the host's load and repeat run to run; a sample the controller cannot answer costs
the wait. The kill, bus-gone, writer-killed, disk-full and flood cases run in real time, where
reacting in wall time is the point (a node whose MCAP writer dies must stop safely:
:mod:`tools.nodelog`).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.authkey import load_auth_key
from bridge.bus import NodeBus, open_bus
from bridge.codec import Codec
from bridge.protocol import ACT, ROAD_NAMES, BenchCommand, ControllerMode, FrameId, PlantMode
from tools.cmd_run import stop_nodes
from tools.errors import BenchError
from tools.faults_actions import fill_disk, kill_writer, mount_small_disk
from tools.faults_rogue import Rogue
from tools.nodeguard import guard_bus
from tools.rig import Rig
from tools.runfiles import PARENT_ENV, StopFlag, enlarge_receive_buffer

IMU_IDS = f"ids={FrameId.IMU_X:#x}-{FrameId.IMU_Z:#x},direction=rx"
ROAD, SPEED = "iso-C", 10.0
LOCKSTEP_TIMEOUT_S = 0.03
FLOOD_HZ = 8000.0  # classic CAN at 1 Mbit/s: ~120 us an 8-byte frame
FLOOD_IDS = ",".join(hex(FrameId[n]) for n in (*ACT, "IMU_X", "IMU_Y", "IMU_Z"))


@dataclass(frozen=True)
class Case:
    """One campaign case: what is injected where, and which counters detect it."""

    name: str
    rate: str
    controller_faults: str | None = None
    plant_faults: str | None = None
    auth: bool = True  # the nodes and the rig authenticate (bridge.auth), as bench run does
    rogue: bool = False
    rogue_kind: str = "act"  # tools.faults_rogue.KINDS: forged ACT_*, forged plane, replay
    kill: str | None = None  # "controller" | "plant": SIGKILL mid road test
    restart: bool = False  # the controller SIGTERMed mid road test and a new one started
    gone: str | None = None  # "controller" | "plant": its bus fails mid road test (fail=)
    writer: str | None = None  # "controller" | "plant": its MCAP writer SIGKILLed mid test
    disk: str | None = None  # "plant": its MCAP on a small tmpfs, filled mid test
    flood: bool = False  # random frames at the bus's rate (tools.flood) during the test
    detect: tuple[str, ...] = ()  # controller IMU verdict counters that see the fault
    exact: bool = False  # detections must equal the injected count
    min_share: float = 0.0  # else at least this share of the injected frames is detected
    passive_too: bool = False  # baseline: a passive road test first
    clock: str = "lockstep"  # realtime where the wall-clock reaction is the point


def imu_case(name: str, rate: str, spec: str, detect: tuple[str, ...], exact: bool = True,
             seed: int = 0, min_share: float = 0.0) -> Case:
    return Case(name, rate, controller_faults=f"{spec},{IMU_IDS},seed={seed}", detect=detect,
                exact=exact, min_share=min_share)


def cases(seed: int = 0) -> list[Case]:
    """Every fault case, baseline first."""
    lost = ("lost",)
    return [
        Case("baseline", "-", passive_too=True),
        imu_case("imu-drop-1%", "1 %", "drop=0.01", lost, seed=seed),
        imu_case("imu-drop-5%", "5 %", "drop=0.05", lost, seed=seed),
        imu_case("imu-drop-20%", "20 %", "drop=0.2", lost, seed=seed),
        imu_case("imu-burst-50ms", "50 ms every 1 s", "burst=50ms@1s", lost, exact=False,
                 seed=seed),
        imu_case("imu-delay-2ticks", "0..4 ms", "jitter=4ms", ("repeated", "counter_jump"),
                 exact=False, seed=seed),
        imu_case("imu-dup", "5 %", "dup=0.05", ("repeated",), seed=seed),
        imu_case("imu-corrupt", "5 %", "corrupt=0.05", ("crc_error",), seed=seed),
        # a stale frame right after a stale frame of its ID is the frame it replaced, with the
        # next counter: E2E takes it for a late frame (the Seq check then drops it as old)
        imu_case("imu-stale", "5 %", "stale=0.05", ("repeated",), exact=False, seed=seed,
                 min_share=0.9),
        imu_case("imu-wrong-dlc", "5 %", "dlc=0.05", ("wrong_length",), seed=seed),
        imu_case("unknown-ids", "5 %", "unknown=0.05", ("unknown_ids",), seed=seed),
        Case("rogue-e2e", "1 per sample per actuator", rogue=True, auth=False),
        Case("rogue-auth", "1 per sample per actuator", rogue=True),
        Case("rogue-plane", "status + 4 posts at 10 Hz, a command at 1 Hz", rogue=True,
             rogue_kind="plane"),
        # the genuine ACT_* of the passive test sent again in the active one (an older epoch)
        Case("rogue-replay", "1 recorded frame per sample per actuator", rogue=True,
             rogue_kind="replay", passive_too=True),
        Case("controller-restarted", "SIGTERM, a new controller at once", restart=True,
             clock="realtime"),
        Case("controller-killed", "SIGKILL", kill="controller", clock="realtime"),
        Case("plant-killed", "SIGKILL", kill="plant", clock="realtime"),
        Case("bus-gone-controller", "fail", gone="controller", clock="realtime"),
        Case("bus-gone-plant", "fail", gone="plant", clock="realtime"),
        Case("controller-writer-killed", "SIGKILL", writer="controller", clock="realtime"),
        Case("plant-writer-killed", "SIGKILL", writer="plant", clock="realtime"),
        Case("plant-disk-full", "tmpfs filled", disk="plant", clock="realtime"),
        Case("flood", f"{FLOOD_HZ:g} Hz asked, random", flood=True, clock="realtime"),
    ]


@dataclass
class Context:
    """Settings shared by the cases."""

    out: Path
    model: Path
    key_file: Path
    duration: float
    seed: int
    port: int
    realtime: bool = True
    show: Any = print


@dataclass
class CaseRun:
    """What happened in one case (files and observations for :mod:`tools.faults_figures`)."""

    case: Case
    folder: Path
    codes: dict[str, int] = field(default_factory=dict)
    results: dict[str, dict[str, float]] = field(default_factory=dict)  # passive/active
    rogue_sent: int = 0
    rig_auth: dict[str, Any] = field(default_factory=dict)  # the rig's signer counts
    timeline: dict[str, float] = field(default_factory=dict)  # wall s since the case began
    retries: int = 0
    first_error: str | None = None
    error: str | None = None
    skipped: str | None = None  # why the case could not run here (not a failure)
    flood: dict[str, Any] = field(default_factory=dict)  # tools.flood's report
    wall_s: float = 0.0
    port: int = 0
    restarted_code: int | None = None  # exit code of the controller stopped for a restart


def _node(cmd: str, argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, PARENT_ENV: str(os.getpid())}  # it stops if this process dies
    with log.open("wb") as fh:
        return subprocess.Popen([sys.executable, "-m", "tools.cli", cmd, *argv], stdout=fh,
                                stderr=subprocess.STDOUT, env=env)


def _argv(ctx: Context, case: Case, name: str, folder: Path, port: int,
          stem: str | None = None) -> list[str]:
    """The node's options; its files are ``stem`` (default ``name``) .mcap and .json."""
    log_dir = folder / "disk" if case.disk == name else folder
    stem = stem or name
    argv = ["--port", str(port), "--mcap", str(log_dir / f"{stem}.mcap"),
            "--stats", str(folder / f"{stem}.json"), "--clock", case.clock]
    if ctx.realtime:
        argv.append("--realtime")
    faults = case.plant_faults if name == "plant" else case.controller_faults
    if case.gone == name:
        faults = f"fail={ctx.duration / 2 + 0.3:g}s"
    if faults:
        argv += ["--faults", faults]
    argv += ["--auth-key-file", str(ctx.key_file)] if case.auth else ["--no-auth"]
    if name == "plant":  # lockstep: a sample the controller cannot answer costs this wait;
        # shorter waits turn a loaded host's scheduling delays into actuator time-outs
        return [*argv, "--seed", str(ctx.seed), "--lockstep-timeout", str(LOCKSTEP_TIMEOUT_S)]
    # lockstep: either node may pause for seconds on MCAP back-pressure (ProcessLog.throttle)
    # on a loaded host, so only the plant-killed case relies on this timeout
    timeout = "2" if "plant" in (case.kill, case.writer, case.disk) else "30"
    # started beside the plant, which may take seconds longer to come up
    return [*argv, "--model", str(ctx.model), "--no-progress", "--plant-timeout", timeout,
            "--plant-start-timeout", "60"]


def run_case(ctx: Context, case: Case, port: int) -> CaseRun:
    """Run ``case`` on udp ``port``; never raises for what the case itself provokes."""
    folder = ctx.out / case.name
    folder.mkdir(parents=True, exist_ok=True)
    run = CaseRun(case, folder, port=port)
    t0 = time.monotonic()
    if case.disk:
        run.skipped = mount_small_disk(folder / "disk")
        if run.skipped:
            return run
    codec = Codec(node="RIG")
    raw = open_bus("udp_multicast", port=port)
    enlarge_receive_buffer(raw)  # lockstep floods the bus: the rig must not miss a result
    key = load_auth_key(ctx.key_file) if case.auth else None
    bus = guard_bus(NodeBus.for_node(raw, codec), codec, key)  # the rig signs its commands
    rig = Rig(bus, codec, {}, {}, StopFlag(), lambda s: None)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    rogue = Rogue(port, case.auth, ctx.seed, case.rogue_kind) if case.rogue else None
    try:
        # kill/gone cases start one node after the other: the node whose bus will fail last,
        # so its fail= time falls in the road test
        order = ["plant", "controller"] if case.gone != "plant" else ["controller", "plant"]
        for name in order:
            procs[name] = _node("sim" if name == "plant" else "control",
                                _argv(ctx, case, name, folder, port), folder / f"{name}.log")
            if (case.gone or case.kill or case.writer or case.disk) and name == order[0]:
                seen = (lambda: rig.plant_mode is not None) if name == "plant" else (
                    lambda: rig.phase is not None)
                _wait(rig, procs, seen, f"the {name} to appear")
        _wait(rig, procs, lambda: rig.phase == "closed_loop" and rig.plant_mode is not None,
              "the plant and the controller in closed loop")
        run.timeline["ready"] = round(time.monotonic() - t0, 2)
        if rogue is not None:
            rogue.start()
        if case.flood:  # flooding before the road test is commanded
            procs["flood"] = flood = subprocess.Popen(
                [sys.executable, "-m", "tools.flood", "--port", str(port), "--rate",
                 str(FLOOD_HZ), "--ids", FLOOD_IDS, "--seconds", "600", "--seed",
                 str(ctx.seed)], stdout=subprocess.PIPE)
            assert flood.stdout is not None
            if not flood.stdout.readline():
                raise BenchError(f"the flood ended (exit {flood.wait()}) before it began")
        if case.disk:  # another process takes the space: the plant's next chunk fails
            fill_disk(folder / "disk")
            run.timeline["disk_filled"] = round(time.monotonic() - t0, 2)
        modes = ["passive", "active"] if case.passive_too else ["active"]
        for mode in modes:
            if mode == "active" and rogue is not None:
                rogue.active.set()
            _road_test(ctx, case, rig, procs, run, mode)
            run.timeline[f"{mode}_done"] = round(time.monotonic() - t0, 2)
        if rogue is not None:
            rogue.active.clear()
        if case.restart:  # the new controller, admitted by the running plant, controls again
            _wait(rig, procs, lambda: rig.phase == "closed_loop",
                  "the restarted controller in closed loop")
            _road_test(ctx, case, rig, procs, run, "active", key="after_restart")
            run.timeline["after_restart_done"] = round(time.monotonic() - t0, 2)
        if case.gone:  # it exits by itself (code 4) once its log is closed
            _exit_within(procs[case.gone], 20.0)
    except BenchError as exc:
        run.error = str(exc)
    finally:
        if rogue is not None:
            rogue.stop.set()
            if rogue.ident is not None:
                rogue.join(2.0)
            else:
                rogue.bus.shutdown()
            run.rogue_sent = rogue.sent
        run.rig_auth = dict(bus.stats().get("signed") or {})
        bus.shutdown()  # nobody reads it any more: do not let it fill up meanwhile
        flooder = procs.pop("flood", None)
        if flooder is not None:
            flooder.terminate()
            with contextlib.suppress(ValueError, subprocess.TimeoutExpired):
                run.flood = json.loads(flooder.communicate(timeout=20)[0] or b"{}")  # the rest
        run.codes = stop_nodes(procs)
        if case.disk:
            subprocess.run(["umount", "-l", str(folder / "disk")], check=False)
        run.timeline["stopped"] = round(time.monotonic() - t0, 2)
    run.wall_s = time.monotonic() - t0
    return run


def run_case_retrying(ctx: Context, case: Case, port: int) -> CaseRun:
    """:func:`run_case`; once more on another port when the nodes never got into closed loop
    (a start-up failure of the host, not a result of the fault: counted in ``retries``)."""
    run = run_case(ctx, case, port)
    if run.error is not None and "ready" not in run.timeline:
        first = run.error
        run = run_case(ctx, case, port + 1000)
        run.retries, run.first_error = 1, first
    return run


def _wait(rig: Rig, procs: dict[str, subprocess.Popen[bytes]], pred: Any, what: str,
          timeout: float = 150.0) -> None:
    """Pump the rig until ``pred()``; ``BenchError`` if a node ended or on timeout."""
    end = time.monotonic() + timeout
    while not pred():
        for name, proc in procs.items():
            if proc.poll() is not None:
                raise BenchError(f"{name} ended (exit {proc.returncode}) before {what}")
        if time.monotonic() > end:
            raise BenchError(f"timed out after {timeout:g} s waiting for {what}")
        rig.pump(0.05)


def _road_test(ctx: Context, case: Case, rig: Rig, procs: dict[str, subprocess.Popen[bytes]],
               run: CaseRun, mode: str, key: str | None = None) -> None:
    """One road test in ``mode``, its result in ``run.results[key or mode]``."""
    key = key or mode
    before = set(rig.results)
    rig.command(BenchCommand.start_road_test, ROAD_NAMES.index(ROAD), SPEED, ctx.duration,
                ctx.seed, ControllerMode[mode])
    t_start = time.monotonic()
    killed = False
    victim = case.kill or case.gone or case.writer or case.disk
    limit = 60.0 + 10.0 * ctx.duration
    end = t_start + limit
    rig.plant_mode = None
    seen_road, idle_since, t_road = False, None, t_start
    while time.monotonic() < end:
        rig.pump(0.02)
        new = [t for t in set(rig.results) - before if len(rig.results[t]) >= 14]
        if new:
            run.results[key] = rig.results[max(new)]
            return
        # the rig may miss the 7 result frames in a lockstep flood (a loaded host): a plant
        # status back to idle after the road-test mode also ends the test (metrics: plant.json)
        if rig.plant_mode == PlantMode.road_test:
            if not seen_road:
                t_road = time.monotonic()
            seen_road = True
        elif seen_road and rig.plant_mode == PlantMode.idle and "plant" not in (case.writer,
                                                                                 case.disk):
            # (a plant stopping on its dead writer says idle too: wait for it to exit)
            if idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > 2.0:
                run.results[key] = {}
                return
        if case.kill and not killed and time.monotonic() - t_start >= ctx.duration / 2:
            procs[case.kill].send_signal(signal.SIGKILL)
            killed = True
        if case.restart and key == "active" and not killed and seen_road and (
                time.monotonic() - t_road >= ctx.duration / 3):
            _restart_controller(ctx, case, rig, procs, run)
            run.timeline["restarted_in_road_test"] = round(time.monotonic() - t_road, 2)
            killed = True
        # the writer dies half-way through the road test as the plant reports it (a rig that
        # missed those statuses: a road test's length after the command)
        now = time.monotonic()
        if case.writer and not killed and (now - t_start >= ctx.duration or (
                seen_road and now - t_road >= ctx.duration / 2)):
            killed = kill_writer(procs[case.writer])
            if killed:
                run.timeline["writer_killed"] = round(time.monotonic() - t_start, 2)
        if victim == "plant" and procs["plant"].poll() is not None:
            if case.kill or case.writer or case.disk:  # the controller gives up by itself
                _exit_within(procs["controller"], 8.0)
            else:
                time.sleep(0.5)  # let the controller react, then stop it
            return
        if victim == "controller" and procs["controller"].poll() is not None:
            victim = None  # the plant finishes the road test passive: wait for its result
    raise BenchError(f"case {case.name}: no {mode} road-test result within {limit:g} s")


def _restart_controller(ctx: Context, case: Case, rig: Rig,
                        procs: dict[str, subprocess.Popen[bytes]], run: CaseRun) -> None:
    """Stop the controller (SIGTERM, as a user restarting it) and start a new one with the same
    key, files ``controller-2.*``: the plant must admit it without a restart of its own."""
    old = procs["controller"]
    old.send_signal(signal.SIGTERM)
    _exit_within(old, 20.0)
    run.restarted_code = old.returncode if old.returncode is not None else -1
    procs["controller"] = _node("control", _argv(ctx, case, "controller", run.folder, run.port,
                                                 "controller-2"),
                                run.folder / "controller-2.log")
    rig.phase = None  # the next phase the rig hears is the new controller's


def _exit_within(proc: subprocess.Popen[bytes], timeout: float) -> None:
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout)


def free_port(base: int | None = None) -> int:
    """A udp port for the first case (cases use consecutive ports)."""
    return base if base is not None else 46000 + os.getpid() % 1000 * 2
