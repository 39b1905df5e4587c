"""``bench identify LOG``: re-run the identification from a recorded campaign.

The log is the controller's or the plant's MCAP, or a candump/ASC/BLF (any format of
:mod:`bridge.logs`) of the same frames. Its frames are fed, in order, to a
:class:`controller.node.ControllerNode` (its public ``feed``, ``sync`` and the built-in
controller's ``wait``) on a bus that sends nowhere, so the very code of the live
run assembles the IMU samples, finds the campaign (``PLANT_Status``, FD profile ``PLANT_FD``, with
``Tick = 0, SimTime = 0`` in mode campaign) and drives the session; the fit and design then run to
the end. From the controller's own MCAP this gives the live model bit for bit (same frames, same
order); from the plant's log or a bus capture, the frames the controller lost on the bus make the
only difference. The settings come from the controller MCAP's metadata, else from the options
(defaults: those of ``bench control``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import can
import numpy as np

from bridge.codec import Codec
from bridge.logs import LogReadReport, iter_frames, log_format
from bridge.mcap_io import McapScan, scan_mcap
from bridge.protocol import FrameId
from controller.node import ControllerNode, ControllerNodeConfig
from tools.checks import input_file, number, output_file
from tools.cmd_control import add_session_arguments, session_config
from tools.errors import BenchError
from tools.runfiles import check_rate, write_json

CAMPAIGN_IDS = {FrameId.IMU_X, FrameId.IMU_Y, FrameId.IMU_Z, FrameId.PLANT_Status,
                FrameId.BENCH_Command}
CAMPAIGN_IDS_FD = {FrameId.PLANT_FD, FrameId.BENCH_Command}  # PLANT_FD: sample and status


class _NoBus:
    """A bus that sends nowhere (the node's answers are not needed offline)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        return None


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("identify", help="re-run the identification from a recorded "
                              "campaign (MCAP, candump, ASC, BLF)")
    p.add_argument("log", help="controller.mcap, plant.mcap or a CAN log of the campaign")
    add_session_arguments(p)
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="tick rate (default: the MCAP's metadata, else 500)")
    p.add_argument("--out", default=None, metavar="FILE", help="write the model here (npz)")
    p.add_argument("--compare", default=None, metavar="MODEL",
                   help="compare with this model file (e.g. the live run's model.npz)")
    p.add_argument("--json", default=None, metavar="FILE|-", help="write the result as JSON")
    p.set_defaults(func=run)


def mcap_settings(path: Path) -> dict[str, str]:
    """The ``controller`` metadata record of an MCAP written by ``bench control`` ({} if none).

    Read by the tolerant scan, so it is found in a file cut short (a killed node) or with a
    damaged summary too; ``bench control`` writes it before the first frame, so the scan stops
    after the first 10,000 messages.
    """
    if path.suffix.lower() != ".mcap":
        return {}
    scan = McapScan()
    with path.open("rb") as fh:
        for _ in scan_mcap(fh, scan):
            found = next((m for m in scan.metadata if m.name == "controller"), None)
            if found is not None:
                return dict(found.metadata)
            if scan.messages > 10_000:
                break
    found = next((m for m in scan.metadata if m.name == "controller"), None)
    return {} if found is None else dict(found.metadata)


def _close(node: ControllerNode) -> None:
    close = getattr(node.controller, "close", None)
    if close is not None:
        close()


def identify_log(path: Path, config: ControllerNodeConfig) -> ControllerNode:
    """Feed the log's campaign frames to a controller node; returns it after the design.

    The frame profile (classic or CAN FD) is the one of the first plant frame in the log.
    """
    node = ControllerNode(_NoBus(), Codec(node="CONTROLLER"), config)
    ids: set[int] | None = None
    early: list[can.Message] = []  # BENCH_Command before the first plant frame, fed in order
    rep = LogReadReport(str(path), path.suffix.lower())
    for msg in iter_frames(path, tolerant=True, report=rep):
        if msg.is_error_frame:
            continue
        if ids is None:
            if msg.arbitration_id == FrameId.BENCH_Command:
                early.append(msg)
                continue
            if msg.arbitration_id in CAMPAIGN_IDS_FD:
                _close(node)
                node = ControllerNode(_NoBus(), Codec(node="CONTROLLER", fd=True), config)
                ids = CAMPAIGN_IDS_FD
            elif msg.arbitration_id in CAMPAIGN_IDS:
                ids = CAMPAIGN_IDS
            else:
                continue
            for m in early:
                node.feed(m)
        if msg.arbitration_id not in ids:
            continue
        node.feed(msg)
        if node.phase in ("identifying", "designing", "closed_loop", "fault"):
            break
    if node.phase not in ("identifying", "designing", "closed_loop", "fault"):
        damage = ("" if rep.complete else f"; the log is damaged: read {rep.frames} frames, "
                  f"stopped at {rep.unit} {rep.stopped_at}: {rep.error}")
        raise BenchError(f"{path}: no complete campaign found (phase {node.phase}, "
                         f"{node.samples} IMU samples): expected a log of a bench campaign "
                         f"(IMU_X/Y/Z and PLANT_Status, or PLANT_FD frames){damage}")
    wait = getattr(node.controller, "wait", None)
    if wait is not None:
        wait()
    _close(node)
    node.sync()
    if node.phase != "closed_loop":
        raise BenchError(f"{path}: identification ended in phase {node.phase}: {node.error}")
    return node


def compare_models(a: Path, b: Path) -> dict[str, float]:
    """Largest absolute difference of each array two model files share."""
    out: dict[str, float] = {}
    with np.load(a, allow_pickle=False) as za, np.load(b, allow_pickle=False) as zb:
        for key in sorted(set(za.files) & set(zb.files)):
            x, y = np.asarray(za[key]), np.asarray(zb[key])
            if x.dtype.kind in "biufc" and x.shape == y.shape:
                out[key] = float(np.max(np.abs(x - y))) if x.size else 0.0
    return out


def run(args: argparse.Namespace) -> int:
    path = Path(args.log)
    log_format(path)
    input_file(path, "log")
    if args.rate is not None:
        check_rate(args.rate)
    if args.campaign_periods is not None and args.campaign_periods < 2:
        raise BenchError(f"--campaign-periods {args.campaign_periods}: expected >= 2")
    number(args.force_limit, "--force-limit", lo=0.0, unit="N")
    if args.compare:
        input_file(args.compare, "--compare")
    output_file(args.out, "--out")
    output_file(args.json, "--json")
    meta = mcap_settings(path)
    rate = args.rate or float(meta.get("rate_hz", 500.0))
    if meta:
        args.method = meta.get("method", args.method)
        args.plan_seed = int(meta.get("plan_seed", args.plan_seed))
        args.force_limit = float(meta.get("force_limit", args.force_limit))
        if meta.get("campaign_periods", "None") != "None" and args.campaign_periods is None:
            args.campaign_periods = int(meta["campaign_periods"])
        if args.vehicle is None and meta.get("vehicle") not in (None, "paper_sedan"):
            args.vehicle = meta["vehicle"]
    out = Path(args.out) if args.out else path.with_name(path.stem + ".identified.npz")
    cfg = ControllerNodeConfig(session=session_config(args, rate), plan_seed=args.plan_seed,
                               campaign_periods=args.campaign_periods, clock="lockstep",
                               model_out=out)
    node = identify_log(path, cfg)
    s = node.session
    assert s is not None and s.identified is not None
    result: dict[str, Any] = {
        "log": str(path), "model": str(out), "rate_hz": rate, "method": cfg.session.method,
        "samples": node.samples, "campaign_ticks": node.campaign_ticks,
        "missing_campaign_samples": s.missing_campaign_samples, "order": s.identified.order,
        "hankel_singular_values": [float(v) for v in s.identified.hankel_singular_values]}
    if args.compare:
        diff = compare_models(out, Path(args.compare))
        result["compare"] = {"model": args.compare, "max_abs_diff": max(diff.values(),
                                                                        default=0.0),
                             "per_array": diff}
    if args.json:
        write_json(args.json, result)
    if args.json != "-":
        print(f"bench identify: {node.samples} samples, campaign {node.campaign_ticks} ticks, "
              f"order {s.identified.order} -> {out}", file=sys.stdout)
        if args.compare:
            print(f"  largest difference from {args.compare}: "
                  f"{result['compare']['max_abs_diff']:.3g}")
    return 0
