"""``bench sim``: the plant node (:mod:`sim.node`) on a CAN bus until Ctrl-C / SIGTERM.

Road tests and campaigns are commanded over the bus (``BENCH_Command`` from the rig, e.g.
``bench run``). On exit: forces to zero, a last status, the MCAP closed, ``--stats`` written.
``--faults``, authentication (``--auth-key-file``, ``--no-auth``): :mod:`tools.nodeguard`.
Exit code 4 when the bus fails while running, 5 when the MCAP writer dies or the stats cannot be
written (:mod:`tools.nodelog`).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import can

from bridge.clock import FIFO_SPIN_S, LockstepClock, RealTimeClock
from bridge.codec import Codec
from bridge.gcwatch import GcPacer
from bridge.replay import realtime
from sim.api import PlantModel
from sim.node import PlantNode, PlantNodeConfig
from sim.vehicle import VehicleParams
from tools.checks import node_options
from tools.cmd_simulate import build_vehicle
from tools.errors import BenchError
from tools.lookahead_args import add_lookahead_options, lookahead_config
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
from tools.plugins import load_object
from tools.runfiles import (
    SpaceReserve,
    StopFlag,
    add_node_arguments,
    bus_description,
    check_rate,
    open_node_bus,
)


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("sim", help="run the plant node (real-time simulator) on a CAN bus",
                              description="The plant: IMU frames out, actuator forces in.")
    add_node_arguments(p)
    add_foxglove_argument(p)
    add_guard_arguments(p)
    p.add_argument("--vehicle", default=None, metavar="FILE",
                   help="vehicle TOML file or built-in name (default paper_sedan)")
    p.add_argument("--imu-noise", default=None, choices=("realistic", "paper", "none"),
                   help="IMU noise profile (default: the vehicle file's)")
    p.add_argument("--seed", type=int, default=0, help="IMU noise seed (default 0)")
    p.add_argument("--cg-shift", type=float, default=0.0, metavar="FRACTION",
                   help="true CG moved FRACTION*a forward and FRACTION*w left (default 0)")
    p.add_argument("--force-limit", type=float, default=5000.0, metavar="N",
                   help="actuator force limit (default 5000 N)")
    p.add_argument("--force-rate-limit", type=float, default=PlantNodeConfig.force_rate_limit,
                   metavar="N/S", help="largest force change per second (default 250000 N/s: "
                   "5 kN in 20 ms)")
    p.add_argument("--force-ramp", type=float, default=PlantNodeConfig.force_ramp_s,
                   metavar="S", help="fallback ramp to zero and re-engagement ramp (default "
                   "0.04 s)")
    p.add_argument("--lockstep-timeout", type=float, default=1.0, metavar="S",
                   help="lockstep: longest wait for the answer (default 1 s: long enough that a "
                   "loaded host still answers every tick, so runs repeat exactly)")
    p.add_argument("--plant", default=None, metavar="PKG.MODULE:CLASS",
                   help="a user's plant model (sim.api.PlantModel, built like sim.plant.Plant; "
                   "default the linear full car)")
    p.add_argument("--mcap", default=None, metavar="FILE", help="log to this MCAP file")
    p.add_argument("--no-truth", action="store_true", help="do not log the true states")
    p.add_argument("--stats", default=None, metavar="FILE|-", help="write the run stats JSON")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many wall seconds (default: until Ctrl-C)")
    add_lookahead_options(p)
    p.set_defaults(func=run)


def load_plant(spec: str, vehicle: VehicleParams, cfg: PlantNodeConfig) -> PlantModel:
    """A user's plant model ``PKG.MODULE:CLASS``, built like :class:`sim.plant.Plant`."""
    made = load_object(spec, "--plant")(vehicle, rate_hz=cfg.rate_hz, imu_noise=cfg.imu_noise,
                                        seed=cfg.seed, cg_shift=cfg.cg_shift)
    if not isinstance(made, PlantModel):
        raise BenchError(f"--plant {spec}: {type(made).__name__} lacks members of "
                         "sim.api.PlantModel (rate_hz, params, record, state, reset, reserve, "
                         "tick, trace)")
    return made


def run(args: argparse.Namespace) -> int:
    rate = check_rate(args.rate)
    node_options(args)  # every option checked before the bus opens
    sys.setswitchinterval(1e-4)  # helper threads hand the GIL back to the loop quickly
    vehicle = build_vehicle(args.vehicle, args.imu_noise)
    cfg = PlantNodeConfig(rate_hz=rate, imu_noise=args.imu_noise, seed=args.seed,
                          cg_shift=args.cg_shift, force_limit=args.force_limit,
                          force_rate_limit=args.force_rate_limit, force_ramp_s=args.force_ramp,
                          log_truth=not args.no_truth,
                          lookahead=lookahead_config(args) if args.lookahead else None)
    check_faults(args.faults)  # bad options fail before any signal handler or bus
    plant = None if args.plant is None else load_plant(args.plant, vehicle, cfg)
    key = auth_key(args)
    stop = StopFlag().install()
    codec = Codec(node="PLANT", fd=args.fd)  # --fd: the CAN FD frame profile
    recorder = FaultRecorder()
    hooks = GuardHooks()
    bus = guard_bus(open_node_bus(args, codec, recorder), codec, key, hooks)
    clock = (LockstepClock(rate, args.lockstep_timeout) if args.clock == "lockstep"
             else RealTimeClock(rate))
    log = node_logger(args, "plant")
    node = PlantNode(bus, codec, clock, vehicle, cfg, log, plant=plant)
    recorder.log = hooks.log = log
    hooks.node = node
    if key is None:
        print(unauthenticated_warning("sim"), file=sys.stderr, flush=True)
    t_end = None if args.duration is None else time.monotonic() + args.duration

    def stop_asked() -> bool:
        return stop() or (t_end is not None and time.monotonic() >= t_end)

    should_stop = LogWatch(stop_asked, log)  # a dead MCAP writer stops the plant too

    reserve = SpaceReserve(args.stats)  # room for the stats on a disk the log fills
    rc = 0
    try:
        if log is not None:
            log.metadata("plant", {"rate_hz": str(rate), "vehicle": vehicle.name,
                                   "seed": str(args.seed), "clock": args.clock,
                                   "cg_shift": str(args.cg_shift),
                                   "imu_noise": str(args.imu_noise),
                                   "faults": str(args.faults), "auth": str(key is not None)})
        print(f"bench sim: plant at {rate:g} Hz ({args.clock}) on {bus_description(bus)}",
              file=sys.stderr, flush=True)
        with realtime(args.realtime) as rt:
            if rt and isinstance(clock, RealTimeClock):
                clock.spin_s = FIFO_SPIN_S
            if log is not None:
                log.log_event("config", sched_fifo=rt, bus=bus_description(bus))
            try:
                with GcPacer() as node.gc:
                    node.run(should_stop)
            except (can.CanError, OSError) as exc:  # the bus went away under the loop
                print(bus_gone_message("sim", exc), file=sys.stderr, flush=True)
                if log is not None:
                    log.log_event("bus_error", tick=node.k, error=str(exc))
                rc = EXIT_BUS_GONE
            if should_stop.failure is not None:
                say("sim", f"{should_stop.failure}; forces zero, plant stopped")
                rc = EXIT_LOG_FAILED
    finally:
        stats = node.stats()
        stats.update(guard_stats(bus, codec))
        stats["bus"] = bus_description(bus)
        stats["signal"] = stop.signal
        if node is not None and node.gc is not None:
            stats["gc"] = node.gc.summary()
        closed = close_log(log, stats)
        bus.shutdown()
        if not write_stats("sim", args.stats, stats, reserve) or (closed and rc == 0):
            rc = rc or EXIT_LOG_FAILED
        if closed and should_stop.failure is None:
            say("sim", closed)
    print(f"bench sim: stopped after {clock.ticks} ticks, {clock.misses} deadline misses",
          file=sys.stderr, flush=True)
    return rc
