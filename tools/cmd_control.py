"""``bench control``: the controller node (:mod:`controller.node`) on a CAN bus.

``--controller`` chooses what answers (:mod:`tools.controllers`: ``lqg`` by default, ``passive``,
a registered name or a user's ``PKG.MODULE:CLASS``). The built-in LQG waits for the plant, runs
the campaign when the rig commands it (``bench run`` does), identifies and designs in a worker
thread, saves the model, then answers every IMU sample in closed loop until Ctrl-C / SIGTERM;
``--model FILE`` starts it in closed loop from a saved model.
Exit codes: 0 on a signal, 3 when the plant is gone (no IMU frames), 4 when the bus fails while
running, 5 when the MCAP writer dies or the stats cannot be written (:mod:`tools.nodelog`), 2 on
a bad option. ``--faults``, authentication (``--auth-key-file``, ``--no-auth``):
:mod:`tools.nodeguard`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import can
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn

from bridge.codec import Codec
from bridge.gcwatch import GcPacer
from bridge.mcap_proc import ProcessLog
from bridge.replay import realtime
from controller.api import ControllerSetup
from controller.node import ControllerNode, ControllerNodeConfig, PlantGoneError
from controller.session import SessionConfig
from sim.vehicle import resolve_vehicle
from tools.checks import add_option_argument, node_options, parse_options
from tools.controllers import make_controller
from tools.nodeguard import (
    EXIT_BUS_GONE,
    FaultRecorder,
    GuardHooks,
    add_guard_arguments,
    auth_key,
    bus_gone_message,
    check_faults,
    guard_bus,
    guard_stats,
    unauthenticated_warning,
)
from tools.nodelog import EXIT_LOG_FAILED, LogWatch, close_log, say, write_stats
from tools.nodemcap import add_foxglove_argument, node_logger
from tools.runfiles import (
    SpaceReserve,
    StopFlag,
    add_node_arguments,
    bus_description,
    check_rate,
    open_node_bus,
)

EXIT_PLANT_GONE = 3
INPUTS = ("q1", "q2", "q3", "q4", "F1", "F2", "F3", "F4")


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("control", help="run the controller node on a CAN bus",
                              description="Campaign, identification, LQG closed loop over CAN.")
    add_session_arguments(p)
    add_node_arguments(p)
    add_foxglove_argument(p)
    add_guard_arguments(p)
    p.add_argument("--controller", default="lqg", metavar="NAME|PKG.MODULE:CLASS",
                   help="what answers the samples: lqg (default), passive, a registered name "
                   "or a user's controller class")
    add_option_argument(p)
    p.add_argument("--model", default=None, metavar="FILE",
                   help="start in closed loop from this saved model (skips the campaign)")
    p.add_argument("--save-model", default=None, metavar="FILE",
                   help="write the identified model here (npz)")
    p.add_argument("--plant-timeout", type=float, default=2.0, metavar="S",
                   help="exit when no IMU frame came for this long (default 2 s)")
    p.add_argument("--plant-start-timeout", type=float, default=None, metavar="S",
                   help="the same before the first IMU frame (default: --plant-timeout)")
    p.add_argument("--mcap", default=None, metavar="FILE", help="log to this MCAP file")
    p.add_argument("--stats", default=None, metavar="FILE|-", help="write the run stats JSON")
    p.add_argument("--no-progress", action="store_true", help="no live progress bar")
    p.set_defaults(func=run)


def add_session_arguments(p: argparse.ArgumentParser) -> None:
    """Options that decide the identified model (shared with ``bench identify``)."""
    p.add_argument("--vehicle", default=None, metavar="FILE",
                   help="nominal vehicle (grey-box start, rattle space; default paper_sedan)")
    p.add_argument("--method", default="grey-box", choices=("grey-box", "black-box"))
    p.add_argument("--plan-seed", type=int, default=0, help="multisine phase seed (default 0)")
    p.add_argument("--force-limit", type=float, default=5000.0, metavar="N")
    p.add_argument("--campaign-periods", type=int, default=None, metavar="N",
                   help="multisine periods averaged (default the plan's 6; >= 2)")


def controller_setup(args: argparse.Namespace, rate: float) -> ControllerSetup:
    """What a controller factory is told (``--controller``), from the options."""
    nominal = resolve_vehicle(args.vehicle).params
    return ControllerSetup(rate_hz=rate, nominal=nominal, force_limit=args.force_limit,
                           seed=args.plan_seed, method=args.method,
                           campaign_periods=args.campaign_periods,
                           model=None if args.model is None else Path(args.model),
                           options=parse_options(getattr(args, "controller_option", None)),
                           clock=args.clock)


def session_config(args: argparse.Namespace, rate: float) -> SessionConfig:
    nominal = resolve_vehicle(args.vehicle).params
    return SessionConfig(rate_hz=rate, method=args.method, nominal=nominal,
                         force_limit=args.force_limit)


class ProgressView:
    """Live campaign progress with the mean coherence of each input path (rich, TTY only)."""

    def __init__(self, enabled: bool) -> None:
        self.console = Console(stderr=True)
        self.enabled = enabled and self.console.is_terminal
        self.bar: Progress | None = None
        self._periods = -1
        self._coh = "coherence: -"
        self._last_phase = ""
        self._task = TaskID(0)

    def __call__(self, node: ControllerNode) -> None:
        s = node.session
        if node.phase != self._last_phase:
            self._last_phase = node.phase
            if not self.enabled:
                print(f"bench control: phase {node.phase}", file=sys.stderr, flush=True)
        if not self.enabled or s is None:
            return
        if node.phase in ("calibrating", "exciting"):
            if self.bar is None:
                self.bar = Progress(TextColumn("campaign"), BarColumn(),
                                    TextColumn("{task.percentage:>3.0f}%  {task.fields[coh]}"),
                                    console=self.console, auto_refresh=False, transient=False)
                self.bar.start()
                self._task = self.bar.add_task("campaign", total=100, coh=self._coh)
            periods = int(s.frf_estimator.periods_done().sum())
            if periods != self._periods:
                self._periods = periods
                coh = s.frf_estimator.estimate().coherence
                with np.errstate(all="ignore"):
                    m = [np.nanmean(coh[:, :, j]) if np.isfinite(coh[:, :, j]).any() else np.nan
                         for j in range(8)]
                self._coh = "coh " + " ".join(
                    f"{n}:{'-' if not np.isfinite(v) else f'{v:.2f}'}" for n, v in zip(INPUTS, m,
                                                                                      strict=True))
            self.bar.update(self._task, completed=100 * s.progress, coh=self._coh)
            self.bar.refresh()
        elif self.bar is not None:
            self.bar.update(self._task, completed=100, coh=self._coh)
            self.bar.refresh()
            self.bar.stop()
            self.bar = None
            self.console.print(f"phase {node.phase}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


def run(args: argparse.Namespace) -> int:
    rate = check_rate(args.rate)
    node_options(args)  # every option checked before the bus opens
    sys.setswitchinterval(1e-4)  # helper threads (log pump, bus) must not hold the GIL for 5 ms
    cfg = ControllerNodeConfig(
        session=session_config(args, rate), plan_seed=args.plan_seed, clock=args.clock,
        campaign_periods=args.campaign_periods,
        plant_timeout_s=args.plant_timeout, plant_start_timeout_s=args.plant_start_timeout,
        model_in=None if args.model is None else Path(args.model),
        model_out=None if args.save_model is None else Path(args.save_model))
    check_faults(args.faults)  # bad options fail before any signal handler or bus
    controller = make_controller(args.controller, controller_setup(args, rate))
    key = auth_key(args)
    stop = StopFlag().install()
    codec = Codec(node="CONTROLLER", fd=args.fd)  # --fd: the CAN FD frame profile
    view = ProgressView(not args.no_progress)
    recorder = FaultRecorder()
    hooks = GuardHooks()
    bus = guard_bus(open_node_bus(args, codec, recorder), codec, key, hooks)
    log: ProcessLog | None = None
    node: ControllerNode | None = None
    watch: LogWatch | None = None
    reserve = SpaceReserve(args.stats)  # room for the stats on a disk the log fills
    rc = 0
    try:
        log = node_logger(args, "controller")
        watch = LogWatch(stop, log)  # a dead MCAP writer stops the controller too
        node = ControllerNode(bus, codec, cfg, log, view, controller=controller)
        recorder.log = hooks.log = log
        hooks.node = node
        if key is None:
            print(unauthenticated_warning("control"), file=sys.stderr, flush=True)
        if log is not None:
            log.metadata("controller", {
                "rate_hz": str(rate), "method": args.method, "plan_seed": str(args.plan_seed),
                "vehicle": str(args.vehicle or "paper_sedan"), "clock": args.clock,
                "controller": args.controller,
                "force_limit": str(args.force_limit), "model_in": str(args.model),
                "campaign_periods": str(args.campaign_periods), "faults": str(args.faults),
                "auth": str(key is not None)})
        print(f"bench control: controller at {rate:g} Hz ({args.clock}) on "
              f"{bus_description(bus)}", file=sys.stderr, flush=True)
        with realtime(args.realtime) as rt:
            if log is not None:
                log.log_event("config", sched_fifo=rt, bus=bus_description(bus))
            try:
                with GcPacer() as node.gc:
                    node.run(watch)
            except PlantGoneError as exc:
                print(f"bench control: {exc}; zero force sent, stopping", file=sys.stderr,
                      flush=True)
                if log is not None:
                    log.log_event("plant_gone", error=str(exc))
                rc = EXIT_PLANT_GONE
            except (can.CanError, OSError) as exc:  # the bus went away under the loop
                print(bus_gone_message("control", exc), file=sys.stderr, flush=True)
                if log is not None:
                    log.log_event("bus_error", error=str(exc))
                rc = EXIT_BUS_GONE
            if watch.failure is not None:
                say("control", f"{watch.failure}; zero force sent, controller stopped")
                rc = EXIT_LOG_FAILED
    finally:
        view.close()
        close = getattr(controller, "close", None)
        if close is not None:
            close()
        stats = node.stats() if node is not None else {}
        stats.update(guard_stats(bus, codec))
        stats["bus"] = bus_description(bus)
        stats["signal"] = stop.signal
        if node is not None and node.gc is not None:
            stats["gc"] = node.gc.summary()
        closed = close_log(log, stats)
        bus.shutdown()
        if not write_stats("control", args.stats, stats, reserve) or (closed and rc == 0):
            rc = rc or EXIT_LOG_FAILED
        if closed and (watch is None or watch.failure is None):
            say("control", closed)
    return rc
