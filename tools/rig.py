"""The rig console of ``bench run``, ``bench test`` and the pytest plugin: it commands the
campaign and the road tests over the bus (``BENCH_Command``) and follows the nodes
(``PLANT_Status``, ``CTRL_Status``, ``PLANT_Result``).

- :class:`Rig`: the console on its bus: pump, wait, command, the results by ``TestId``;
- :func:`bring_up`, :func:`road_test`, :func:`run_tests`: the steps of a run.
"""

from __future__ import annotations

import argparse
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bridge.codec import Codec
from bridge.protocol import ROAD_NAMES, BenchCommand, ControllerMode, FrameId, Phase
from tools.dut import appeared, wants_campaign
from tools.errors import BenchError
from tools.rigwait import ResultWait
from tools.runfiles import StopFlag

WATCH = frozenset({FrameId.PLANT_Status, FrameId.CTRL_Status, FrameId.PLANT_Result})
WATCH_FD = frozenset({FrameId.PLANT_FD, FrameId.CTRL_Status, FrameId.PLANT_Result})  # --fd
AUTH_FRAMES = frozenset({FrameId.AUTH_PLANT, FrameId.AUTH_CTRL})  # the nodes' syncs and tags


class InterruptedRunError(BenchError):
    """Ctrl-C / SIGTERM during the run."""


class ChildCrashError(BenchError):
    """A node process ended on its own."""


class Rig:
    """The console's view of the bus and of the two child processes."""

    def __init__(self, bus: Any, codec: Codec, procs: dict[str, subprocess.Popen[bytes]],
                 logs: dict[str, Path], stop: StopFlag, show: Callable[[str], None]) -> None:
        self.bus, self.codec, self.procs, self.logs, self.stop = bus, codec, procs, logs, stop
        self.show = show
        self.phase: str | None = None
        self.progress = 0.0
        self.ctrl_flags = 0
        self.plant_mode: int | None = None
        self.plant_flags = 0
        self.results: dict[int, dict[str, float]] = {}
        self.sent = 0
        self.campaigns = 0  # start_campaign commands sent
        self.watch = WATCH_FD if codec.fd else WATCH

    def pump(self, timeout: float) -> None:
        """Receive for up to ``timeout`` s; raise on a stop signal or a dead child."""
        end = time.monotonic() + timeout
        while True:
            if self.stop():
                raise InterruptedRunError("interrupted")
            for name, proc in self.procs.items():
                rc = proc.poll()
                if rc is not None:
                    raise ChildCrashError(f"{name} process ended (exit {rc}): "
                                          f"{tail(self.logs[name])}")
            left = end - time.monotonic()
            if left <= 0:
                return
            msg = self.bus.recv(min(left, 0.05))
            n = 0
            while msg is not None:  # drain, but never for ever: lockstep floods the bus
                if msg.arbitration_id in self.watch:
                    self._handle(msg)
                n += 1
                if n >= 2000:
                    break
                msg = self.bus.recv(0.0)

    def _handle(self, msg: Any) -> None:
        d = self.codec.decode(msg)
        if not d.valid:
            return
        s = d.signals
        if d.name == "CTRL_Status":
            phase = Phase(int(s["Phase"])).name
            self.progress = float(s["Progress"])
            self.ctrl_flags = int(s["FaultFlags"])
            if phase != self.phase:
                self.phase = phase
                self.show(f"controller: {phase}")
        elif d.name in ("PLANT_Status", "PLANT_FD"):
            self.plant_mode, self.plant_flags = int(s["Mode"]), int(s["FaultFlags"])
        elif d.name == "PLANT_Result":
            self.results.setdefault(int(s["TestId"]), {}).update(
                {k: v for k, v in s.items() if k not in ("CRC", "Counter", "TestId")})

    def wait_for(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise BenchError(f"timed out after {timeout:g} s waiting for {what}")
            self.pump(0.05)

    def command(self, command: int, road: int = 0, speed: float = 0.0, duration: float = 0.0,
                seed: int = 0, active: int = 0) -> None:
        self.bus.send(self.codec.encode("BENCH_Command", {
            "Command": command, "RoadId": road, "Speed": speed, "Duration": duration,
            "Seed": seed & 0xFFFF, "ControllerMode": active}))
        self.sent += 1
        if command == BenchCommand.start_campaign:
            self.campaigns += 1


def tail(path: Path, n: int = 3) -> str:
    """The last ``n`` non-empty lines of a log file, joined (or a note)."""
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return "(no log)"
    return " | ".join(lines[-n:]) or "(empty log)"


def run_tests(rig: Rig, args: argparse.Namespace, roads: list[tuple[str, float, float]],
              log: Callable[[str], None]) -> dict[str, dict[str, int]]:
    """Campaign (unless --model) then passive and active tests; returns road -> mode -> TestId."""
    bring_up(rig, args, log)
    ids: dict[str, dict[str, int]] = {}
    for name, speed, duration in roads:
        for mode in ("passive", "active"):
            ids.setdefault(name, {})[mode] = road_test(rig, name, speed, duration, args.seed,
                                                       mode, log)
    rig.command(BenchCommand.stop)
    return ids


def bring_up(rig: Rig, args: argparse.Namespace, log: Callable[[str], None]) -> None:
    """Wait for the nodes, command the campaign if one is wanted, wait for the closed loop."""
    rig.wait_for(lambda: appeared(rig, args.dut), args.start_timeout,
                 "the plant" + ("" if args.dut == "controller" else " and the controller")
                 + " to appear on the bus")
    rig.pump(0.5)  # every node's first status (a device under test may send none)
    t0 = time.monotonic()
    if wants_campaign(rig, args):
        log("rig: start_campaign")
        rig.command(BenchCommand.start_campaign)
        rig.wait_for(lambda: rig.phase not in ("waiting",), 10.0, "the campaign to start")
        rig.wait_for(lambda: rig.phase not in ("calibrating", "exciting"), 600.0,
                     "the campaign to end")
        rig.command(BenchCommand.stop)  # the plant's campaign and its integrity record end
    if rig.phase is not None:
        rig.wait_for(lambda: rig.phase in ("closed_loop", "fault", "stopped"), 600.0,
                     "the controller to reach closed loop")
    if rig.phase not in (None, "closed_loop"):
        log_tail = tail(rig.logs["controller"]) if "controller" in rig.logs else "its own log"
        raise BenchError(f"the controller ended in phase {rig.phase} (see controller.log: "
                         f"{log_tail})")
    log(f"rig: campaign and design took {time.monotonic() - t0:.1f} s wall")


def road_test(rig: Rig, name: str, speed: float, duration: float, seed: int, mode: str,
              log: Callable[[str], None]) -> int:
    """Command one road test and wait for its result; returns its TestId."""
    before = set(rig.results)
    log(f"rig: road test {name} {speed:g} m/s {duration:g} s, {mode}")
    rig.command(BenchCommand.start_road_test, ROAD_NAMES.index(name), speed, duration, seed,
                ControllerMode[mode])

    done = ResultWait(rig, before, f"the {name} {mode} test")  # bounded once it ran
    rig.wait_for(done, 60.0 + 20.0 * duration, f"the {name} {mode} result")
    return max(set(rig.results) - before)
