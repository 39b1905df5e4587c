"""``bench simulate``: run the vehicle offline over a road and print the metrics.

Offline, no bus, deterministic. Passive by default; ``--controller NAME`` (a name of
:mod:`tools.controllers`, e.g. ``lqg``, ``preview-lqg``, or a user's ``PKG.MODULE:CLASS``) hands
over to ``tools.offline.run_controlled`` (the closed-loop runner), which reuses
:func:`build_road` and :func:`build_vehicle` from here; the rungs of the ladder of limits that
need the truth (``full-state-lqr``, ``clairvoyant``, ``clairvoyant-minimax``) to
``tools.limits.run_limit``. ``--model RUN/model.npz`` runs the road test with a saved controller
instead of identifying again (``tools.offline.run_with_model``): the same seed gives what the bus
run of that model should give.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any

from rich.console import Console
from rich.table import Table

from fullcar.paper import PAPER_ACTIVE, PAPER_PASSIVE
from sim.metrics import trace_metrics
from sim.plant import Plant
from sim.roads import ISO_CLASSES, Road, make_road, road_defaults
from sim.vehicle import VehicleParams, resolve_vehicle
from tools.checks import add_option_argument, input_file, number, output_file, parse_options
from tools.errors import BenchError
from tools.lookahead_args import add_lookahead_options, lookahead_config
from tools.units import metric_label

ROADS = ("bumpy", *(f"iso-{c}" for c in ISO_CLASSES))
#: The rungs of the ladder of limits that need the truth (``tools.limits.CONTROLLERS``).
LIMITS = ("full-state-lqr", "clairvoyant", "clairvoyant-minimax")
MAX_RATE_HZ = 100_000.0  # far past any IMU or actuator; above it the run is a typo
ISO_NOTE = (
    "paper's ISO road: class C, but its passive values sit ~20% below Gd(n0) = 256e-6 m^3 "
    "(the class's geometric mean, used here); they match Gd(n0) ~ 160e-6"
)


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "simulate", help="run the vehicle offline over a road and print the metrics",
        description="Offline, deterministic simulation over the bumpy road or an ISO 8608 road.",
    )
    p.add_argument("--road", default="bumpy", choices=ROADS,
                   help="road (default bumpy; iso-A .. iso-H are ISO 8608 classes)")
    p.add_argument("--speed", type=float, default=None, metavar="M/S",
                   help="vehicle speed (default 20 for bumpy, 10 for iso-*)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="run length and metric window (default 4.3 for bumpy, 10 for iso-*)")
    p.add_argument("--vehicle", default=None, metavar="FILE",
                   help="vehicle TOML file or built-in name (default paper_sedan)")
    p.add_argument("--imu-noise", default=None, choices=("realistic", "paper"),
                   help="IMU noise profile (default: the vehicle file's)")
    p.add_argument("--seed", type=int, default=0, help="seed of road and IMU noise (default 0)")
    p.add_argument("--rate", type=float, default=500.0, metavar="HZ",
                   help="plant rate (default 500)")
    p.add_argument("--json", default=None, metavar="FILE|-",
                   help="write the result as one JSON object to FILE (- for stdout)")
    p.add_argument("--controller", default="passive", metavar="NAME|PKG.MODULE:CLASS",
                   help="passive (default), lqg, preview-lqg, lookahead, a registered name or a "
                   "user's controller class (tools.controllers), or a rung of the ladder of limits "
                   "that uses the truth (full-state-lqr, clairvoyant, clairvoyant-minimax)")
    add_option_argument(p)
    p.add_argument("--method", default="grey-box", choices=("grey-box", "black-box"),
                   help="identification method for the controllers (default grey-box)")
    p.add_argument("--cg-shift", type=float, default=0.0, metavar="FRACTION",
                   help="true CG moved FRACTION*a forward and FRACTION*w left (default 0)")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="closed loop with this saved controller (bench run's RUN/model.npz, "
                   "bench control --save-model) instead of a campaign and identification")
    p.add_argument("--force-limit", type=float, default=5000.0, metavar="N",
                   help="actuator force saturation for the controllers (default 5000)")
    add_lookahead_options(p, sim=False)
    p.set_defaults(func=run)


def build_vehicle(spec: str | None, imu_noise: str | None = None) -> VehicleParams:
    """The vehicle from ``--vehicle`` (file or built-in name) with an optional noise override."""
    return resolve_vehicle(spec).with_noise(imu_noise)


def build_road(name: str, speed: float | None, duration: float | None,
               vehicle: VehicleParams, rate: float, seed: int) -> Road:
    """The road for a run; ``None`` speed/duration take the road's defaults.

    The wheelbase (rear-wheel delay) is the vehicle file's ``a + b``.
    """
    return make_road(name, speed, duration, vehicle.params.wheelbase, rate, seed)


def run_passive(args: argparse.Namespace, vehicle: VehicleParams,
                road: Road) -> dict[str, float | list[float]]:
    """The passive plant over the road; metrics from its true motion."""
    plant = Plant(vehicle, rate_hz=args.rate, imu_noise=args.imu_noise, seed=args.seed,
                  cg_shift=args.cg_shift)
    trace = plant.run(road.v)
    return trace_metrics(trace, plant.params, plant.rate_hz)


def run(args: argparse.Namespace) -> int:
    number(args.rate, "--rate", lo=0.0, hi=MAX_RATE_HZ, unit="Hz")
    number(args.force_limit, "--force-limit", lo=0.0, unit="N")
    output_file(args.json, "--json")
    model = getattr(args, "model", None)
    if model is not None:
        input_file(model, "--model")
        if args.controller in ("preview-lqg", *LIMITS):
            raise BenchError(f"--model with --controller {args.controller}: expected lqg (the "
                             "saved controller is an LQG)")
        args.controller = "lqg"
    vehicle = build_vehicle(args.vehicle, args.imu_noise)
    speed0, duration0 = road_defaults(args.road)
    speed = speed0 if args.speed is None else args.speed
    duration = duration0 if args.duration is None else args.duration
    road = build_road(args.road, speed, duration, vehicle, args.rate, args.seed)
    metrics: dict[str, Any] = {}
    if args.controller == "passive":
        metrics = run_passive(args, vehicle, road)
    elif args.controller in LIMITS:
        offline = importlib.import_module("tools.limits")
    else:
        offline = importlib.import_module("tools.offline")
        importlib.import_module("tools.controllers").factory(args.controller)  # fails early
        parse_options(args.controller_option)
    result: dict[str, Any] = {
        "road": args.road, "speed_mps": speed, "duration_s": duration,
        "vehicle": vehicle.name, "controller": args.controller,
    }
    if args.controller == "passive":
        result["metrics"] = metrics
    elif args.controller in LIMITS:
        result.update(offline.run_limit(args, vehicle, road))
    else:
        # metrics, passive_metrics (the LQG: oracle_metrics, identification, design)
        result.update(offline.run_controlled(
            vehicle, road, args.controller, rate_hz=args.rate, seed=args.seed,
            imu_noise=args.imu_noise, cg_shift=args.cg_shift, method=args.method,
            force_limit=args.force_limit, options=parse_options(args.controller_option),
            lookahead=lookahead_config(args))
            if model is None
            else offline.run_with_model(args, vehicle, road, model))
    if args.json == "-":
        print(json.dumps(result))
        return 0
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")
    print_table(result)
    return 0


def _flat(metrics: dict[str, Any]) -> dict[str, float]:
    """Metrics with the per-corner lists spread out: ``rms_eta`` -> ``rms_eta[1..4]``."""
    out: dict[str, float] = {}
    for name, value in metrics.items():
        if isinstance(value, list):
            for i, v in enumerate(value):
                out[f"{name}[{i + 1}]"] = float(v)
        else:
            out[name] = float(value)
    return out


def print_table(result: dict[str, Any]) -> None:
    """The metrics as a rich table; beside the paper's Table 2 for the paper sedan and roads.

    A controlled run shows the active metrics, the passive and oracle runs on the same road and
    seed, and the active/passive ratio next to the paper's.
    """
    road = result["road"]
    comparable = (
        road in PAPER_PASSIVE and result["vehicle"] == "paper_sedan"
        and result["speed_mps"] == (20.0 if road == "bumpy" else 10.0)
    )
    title = (f"{result['controller']} {result['vehicle']} on {road} at "
             f"{result['speed_mps']:g} m/s, {result['duration_s']:g} s")
    active = _flat(result["metrics"])
    passive = _flat(result.get("passive_metrics", {}))
    oracle = _flat(result.get("oracle_metrics", {}))
    paper_p = _flat(PAPER_PASSIVE[road]) if comparable else {}
    paper_a = _flat(PAPER_ACTIVE[road]) if comparable and passive else {}
    table = Table(title=title)
    table.add_column("measure")
    table.add_column(result["controller"], justify="right")
    # A controlled run compares ratios with the paper's; a passive run the values themselves.
    columns: list[tuple[str, dict[str, float]]] = (
        [("passive", passive), ("oracle", oracle)] if passive else [("paper passive", paper_p)])
    columns = [(label, values) for label, values in columns if values]
    for label, _ in columns:
        table.add_column(label, justify="right")
    if passive:
        table.add_column("ratio", justify="right")
    elif paper_p:
        table.add_column("ours / paper", justify="right")
    if paper_a:
        table.add_column("paper ratio", justify="right")
    for name, value in active.items():
        row = [metric_label(name), f"{value:.4g}"]
        row += [f"{values[name]:.4g}" if name in values else "" for _, values in columns]
        if passive:
            ref = passive.get(name, 0.0)
            row.append(f"{value / ref:.3f}" if ref else "")
        elif paper_p:
            ref = paper_p.get(name, 0.0)
            row.append(f"{value / ref:.3f}" if ref else "")
        if paper_a:
            ref = paper_p.get(name, 0.0)
            row.append(f"{paper_a[name] / ref:.3f}" if ref and name in paper_a else "")
        table.add_row(*row)
    console = Console(file=sys.stdout)
    console.print(table)
    if comparable and result["road"] == "iso-C":
        console.print(ISO_NOTE)
    if result.get("limits"):
        console.print(importlib.import_module("tools.limits").limits_line(result))
