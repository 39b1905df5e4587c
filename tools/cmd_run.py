"""``bench run``: the whole bench: plant and controller processes, campaign, road tests, summary.

This process is the RIG (operator console): it starts ``bench sim`` and ``bench control`` as two
processes on the same bus, sends ``BENCH_Command`` frames (campaign, then a passive and an active
road test on each paper road) and listens to ``CTRL_Status``, ``PLANT_Status`` and
``PLANT_Result``. At the end it stops both (SIGINT: actuators to zero, MCAP closed) and writes
``summary.json`` / ``summary.md`` (see :mod:`tools.summary`) into the run folder beside
``plant.mcap``, ``controller.mcap``, ``model.npz`` and the two processes' logs.

``--dut controller|plant`` leaves one node out: the device under test on the bus takes its
place (:mod:`tools.dut`).

Authentication (:mod:`bridge.auth`): with both nodes ours, every run makes a new random key and
session and hands them to the nodes in their environment; the rig signs its commands with them
too. ``--no-auth`` runs unauthenticated (one warning line). With ``--dut`` the device is not ours:
unauthenticated (the same warning) unless ``--auth-key-file`` gives a key it shares.

Ctrl-C: both children receive it too (same process group) and stop cleanly; this process waits
for them and writes what it has. A child that dies is reported with its exit code and the end of
its log; the other one is stopped (the plant falls back to passive by itself first).

Exit codes: 0 done, every result valid; 1 the run failed; 2 a bad option; 3 a road test or the
campaign is not valid (:mod:`tools.run_integrity`; ``--allow-invalid``: 0); 130 interrupted.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from bridge.authkey import AuthKey
from bridge.codec import Codec
from bridge.guardbus import GuardBus
from sim.vehicle import resolve_vehicle
from tools.benchlock import lock_bus, lock_folder, probe_bus, probe_ids, release_locks
from tools.checks import bus_reaches_peers, node_options
from tools.dut import (
    add_dut_arguments,
    dut_frames,
    roads_from_rig,
    started,
)
from tools.errors import BenchError
from tools.nodeguard import (
    add_auth_arguments,
    auth_key,
    check_faults,
    guard_bus,
    unauthenticated_warning,
)
from tools.nodemcap import add_foxglove_argument, foxglove_node_args
from tools.rig import (
    AUTH_FRAMES,
    WATCH,
    WATCH_FD,
    ChildCrashError,
    InterruptedRunError,
    Rig,
    run_tests,
)
from tools.run_integrity import EXIT_INVALID, final_exit_code, run_valid
from tools.runfiles import (
    PARENT_ENV,
    SpaceReserve,
    StopFlag,
    add_node_arguments,
    bus_description,
    check_rate,
    open_node_bus,
    run_folder,
    write_json,
)
from tools.summary import build_summary, print_summary, write_markdown

PAPER_ROADS = (("bumpy", 20.0, 4.3), ("iso-C", 10.0, 10.0))


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "run", help="the whole bench: plant + controller processes, campaign, road tests, Table 2",
        epilog=f"exit codes: 0 done, every result valid; 1 the run failed; 2 a bad option; "
        f"{EXIT_INVALID} a road test or the campaign is not valid (a fallback, or more than "
        "0.1 % of its ticks missed: see the Integrity table); 130 interrupted")
    add_node_arguments(p)
    add_foxglove_argument(p, "the plant's topics (on PORT) and the controller's (PORT + 1)")
    p.add_argument("--out", default=None, metavar="DIR", help="run folder (default runs/<time>)")
    p.add_argument("--json", default=None, metavar="FILE|-", help="also write the summary here")
    p.add_argument("--seed", type=int, default=0, help="road and IMU noise seed (default 0)")
    p.add_argument("--vehicle", default=None, metavar="FILE", help="vehicle (default paper_sedan)")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="skip the campaign: the controller starts from this saved model")
    p.add_argument("--roads", default="bumpy,iso-C",
                   help="comma-separated paper roads to test (default bumpy,iso-C; '' none)")
    p.add_argument("--campaign-periods", type=int, default=None, metavar="N",
                   help="multisine periods of the campaign (default the plan's 6; >= 2)")
    p.add_argument("--no-realtime", action="store_true",
                   help="do not ask for SCHED_FIFO for the two nodes (asked by default; "
                   "refused quietly without root/CAP_SYS_NICE)")
    p.add_argument("--plant-faults", default=None, metavar="SPEC",
                   help="bench sim --faults SPEC (fault injection on the plant's bus)")
    p.add_argument("--controller-faults", default=None, metavar="SPEC",
                   help="bench control --faults SPEC (fault injection on the controller's bus)")
    add_auth_arguments(p)
    p.add_argument("--lockstep-timeout", type=float, default=None, metavar="S",
                   help="lockstep: the plant's longest wait for the answer (default bench sim's "
                   "1 s; the summary counts the ticks that timed out)")
    p.add_argument("--allow-invalid", action="store_true",
                   help=f"exit 0 even when a test is not valid (default: exit {EXIT_INVALID})")
    p.add_argument("--start-timeout", type=float, default=30.0, metavar="S",
                   help="wait this long for both nodes to appear (default 30 s)")
    add_dut_arguments(p)
    p.set_defaults(func=run)


def _common_args(args: argparse.Namespace) -> list[str]:
    out = ["--rate", repr(args.rate), "--clock", args.clock]
    for flag, value in (("-i", args.interface), ("-c", args.channel), ("-b", args.bitrate),
                        ("--port", args.port), ("--data-bitrate", args.data_bitrate)):
        if value is not None:
            out += [flag, str(value)]
    for flag, items in (("--timing", args.timing), ("--bus-kwargs", args.bus_kwargs)):
        if items:
            out += [flag, *items]
    if args.fd:
        out.append("--fd")
    if not args.no_realtime:
        out.append("--realtime")
    if not args.mcap_decoded:
        out.append("--no-mcap-decoded")
    return out


def run_key(args: argparse.Namespace) -> AuthKey | None:
    """The run's key: ``--auth-key-file`` (or ``$SUSPENSION_BENCH_AUTH_KEY``) when given (with a
    new session unless a device under test shares it), a new random one when both nodes are
    ours, None with ``--no-auth`` or a device under test without a key."""
    shared = auth_key(args)
    if shared is not None and not args.dut:  # our two nodes: a new session all the same
        return AuthKey(shared.key, AuthKey.generate().session)
    if shared is not None or getattr(args, "no_auth", False) or args.dut:
        return shared
    return AuthKey.generate()


def rig_bus(args: argparse.Namespace, codec: Codec, key: AuthKey | None) -> Any:
    """The rig's bus: the frames it watches and the nodes' authentication frames."""
    watch = WATCH_FD if args.fd else WATCH
    return guard_bus(open_node_bus(args, codec, receive_ids=watch | AUTH_FRAMES), codec, key)


def start_nodes(args: argparse.Namespace, folder: Path, key: AuthKey | None = None
                ) -> tuple[dict[str, subprocess.Popen[bytes]], dict[str, Path]]:
    """Start the plant and the controller (the ones not under test); ``key`` goes to them in
    their environment, never on a command line."""
    common = _common_args(args)
    vehicle = ["--vehicle", args.vehicle] if args.vehicle else []
    cmds = {
        "plant": ["sim", *common, *vehicle, "--seed", str(args.seed), "--mcap",
                  str(folder / "plant.mcap"), "--stats", str(folder / "plant.json")],
        "controller": ["control", *common, *vehicle, "--plan-seed", str(args.seed),
                       "--mcap", str(folder / "controller.mcap"),
                       "--stats", str(folder / "controller.json"), "--no-progress",
                       "--save-model", str(folder / "model.npz"), "--plant-timeout", "5",
                       # started beside the plant, which may take longer to come up
                       "--plant-start-timeout", repr(args.start_timeout)],
    }
    if args.lockstep_timeout is not None:
        cmds["plant"] += ["--lockstep-timeout", repr(args.lockstep_timeout)]
    if args.model:
        cmds["controller"] += ["--model", args.model]
    if args.controller:
        cmds["controller"] += ["--controller", args.controller]
    if args.controller == "lookahead":  # that controller comes with its road sensor
        cmds["plant"].append("--lookahead")
    for option in getattr(args, "controller_option", None) or []:
        cmds["controller"] += ["--controller-option", option]
    if args.campaign_periods is not None:
        cmds["controller"] += ["--campaign-periods", str(args.campaign_periods)]
    for name, spec in (("plant", args.plant_faults), ("controller", args.controller_faults)):
        if spec:
            cmds[name] += ["--faults", spec]
        if key is None:
            cmds[name].append("--no-auth")
    for name, extra in foxglove_node_args(args).items():
        cmds[name] += extra
    procs, logs = {}, {}
    env = {**os.environ, **(key.environ() if key is not None else {}),
           PARENT_ENV: str(os.getpid())}  # the nodes stop if this process dies
    for name, argv in ((n, cmds[n]) for n in started(args.dut)):
        logs[name] = folder / f"{name}.log"
        with logs[name].open("wb") as fh:
            procs[name] = subprocess.Popen([sys.executable, "-m", "tools.cli", *argv],
                                           stdout=fh, stderr=subprocess.STDOUT, env=env)
    return procs, logs


STOP_TIMEOUT_S = 60.0  # a node's MCAP writer drains its queue first: tens of s on a busy host


def stop_nodes(procs: dict[str, subprocess.Popen[bytes]],
               timeout: float = STOP_TIMEOUT_S) -> dict[str, int]:
    """SIGINT each live child, wait up to ``timeout`` s, SIGKILL what is left; return the exit
    codes."""
    for proc in procs.values():
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    end = time.monotonic() + timeout
    codes = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            codes[name] = proc.wait()
    return codes


def check_alone(args: argparse.Namespace) -> None:
    """Refuse to start beside another bench on the same bus (:mod:`tools.benchlock`)."""
    codec = Codec(node="RIG", fd=args.fd)
    probe = open_node_bus(args, codec, receive_ids=[  # the device under test is expected there
        i for n, i in probe_ids().items() if n not in dut_frames(args.dut)])
    try:
        info = bus_description(probe)
        lock_bus(info, Path(args.out) if args.out else None)
        probe_bus(probe, info)
    finally:
        probe.shutdown()


def run(args: argparse.Namespace) -> int:
    try:
        return run_alone(args)
    finally:
        release_locks()


def run_alone(args: argparse.Namespace) -> int:
    """The run, once :func:`check_alone` passed (the bus and folder locks held till the end)."""
    check_rate(args.rate)
    node_options(args)  # every option checked before the bus opens
    check_faults(args.plant_faults)
    check_faults(args.controller_faults)
    key = run_key(args)  # a bad key file fails here, not in both children
    roads = []
    for name in (r.strip() for r in args.roads.split(",") if r.strip()):
        match = [r for r in PAPER_ROADS if r[0] == name]
        if not match:
            raise BenchError(f"--roads {name!r}: expected some of "
                             f"{','.join(r[0] for r in PAPER_ROADS)}")
        roads.append(match[0])
    bus_reaches_peers(args)
    check_alone(args)  # a second bench on this bus, or in this folder, is refused here
    folder = run_folder(args.out)
    lock_folder(folder)
    quiet = args.json == "-"

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    stop = StopFlag().install()
    codec = Codec(node="RIG", fd=args.fd)  # --fd: the nodes use the CAN FD frame profile
    bus = rig_bus(args, codec, key)
    bus_info = bus_description(bus)
    t_start = time.monotonic()
    reserve = SpaceReserve(folder / "summary.json", 512 << 10)  # the logs may fill the disk
    if key is None:
        log(unauthenticated_warning("run"))
    procs, logs = start_nodes(args, folder, key)
    rig = Rig(bus, codec, procs, logs, stop, log)
    error: str | None = None
    rc = 0
    ids: dict[str, dict[str, int]] = {}
    try:
        log(f"bench run: {folder} ({args.clock}, {args.rate:g} Hz, {bus_info})"
            + (f", device under test: the {args.dut}" if args.dut else ""))
        if args.foxglove:
            log(f"bench run: Foxglove live view on ws://127.0.0.1:{args.foxglove} (plant), "
                f"ws://127.0.0.1:{args.foxglove + 1} (controller)")
        ids = run_tests(rig, args, roads, log)
    except InterruptedRunError:
        error, rc = "interrupted (Ctrl-C / SIGTERM): both nodes stopped", 130
    except ChildCrashError as exc:
        error, rc = str(exc), 1
    except BenchError as exc:
        error, rc = str(exc), 1
    finally:
        codes = stop_nodes(procs)
        bus.shutdown()
        SpaceReserve.clean(folder)  # a node killed after the stop timeout leaves its reserve
    if error is None:
        error = missing_results(folder, codes)
        rc = 1 if error else rc
    if error:
        log(f"bench run: {error}")
    summary = build_summary(args, folder, rig.results, codes, bus_info,
                            time.monotonic() - t_start, error, campaign_ran=rig.campaigns > 0)
    if args.dut == "plant":  # the external plant's PLANT_Result frames are the metrics
        summary["roads"] = roads_from_rig(ids, rig.results,
                                          resolve_vehicle(args.vehicle).params)
        summary["valid"] = run_valid(summary)  # no integrity records: not vouched for
    summary["dut"] = args.dut
    # what the rig's own guard refused or found (a node it never heard from shows here)
    summary["rig_auth"] = rig.bus.stats() if isinstance(rig.bus, GuardBus) else None
    reserve.release()
    try:
        write_json(folder / "summary.json", summary)
        write_markdown(folder / "summary.md", summary)
        if args.json:
            write_json(args.json, summary)
    except OSError as exc:
        log(f"bench run: cannot write the summary in {folder}: {exc.strerror or exc}")
        rc = rc or 1
    if not quiet:
        print_summary(summary)
    if rc == 0 and not summary["valid"]:
        log("bench run: not every result is the controller's (see the Integrity table)"
            + ("" if args.allow_invalid else f"; exit {EXIT_INVALID}"))
    return final_exit_code(summary, rc, args.allow_invalid)


def missing_results(folder: Path, codes: dict[str, int]) -> str | None:
    """Why a run whose tests all finished still has no complete record, or None.

    A node that exited non-zero (its MCAP writer died, its stats could not be written) or a
    plant whose stats file lacks the road results leaves the run without its evidence.
    """
    bad = {n: c for n, c in codes.items() if c != 0}
    if bad:
        return "node exit codes " + ", ".join(f"{n} {c}" for n, c in bad.items()) + (
            " after the tests: the record is incomplete (see the node logs)")
    if "plant" in codes and not (folder / "plant.json").is_file():  # our plant ran
        return f"the plant wrote no {folder / 'plant.json'}: no road results on record"
    return None
