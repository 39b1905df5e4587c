"""``bench faults``: the closed loop under each fault case, a table of figures.

Runs :func:`tools.faults_campaign.cases` (baseline first, then the others ``--jobs`` at a time on
their own udp ports), computes the figures (:mod:`tools.faults_figures`) and writes
``faults.json`` and ``faults.md`` into the run folder. ``--json -`` prints
``{"cases": [{"case": name, "passed": bool, ...}]}``. The controller starts from a saved model:
``--model FILE`` or one identified offline here (short multisine campaign, a few seconds).
Exit code 0 when every case passed, 1 otherwise, 2 on a bad option.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from tools.checks import output_dir, output_file
from tools.errors import BenchError
from tools.faults_campaign import Case, CaseRun, Context, cases, free_port, run_case_retrying
from tools.faults_figures import figures, markdown
from tools.runfiles import run_folder, write_json

QUICK_S, FULL_S = 2.0, 10.0


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("faults", help="fault-injection campaign: the loop under dropped, "
                              "delayed, corrupted and forged frames, killed nodes, a lost bus")
    p.add_argument("--quick", action="store_true",
                   help=f"every case briefly ({QUICK_S:g} s road tests; CI-sized)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help=f"road-test length per case (default {FULL_S:g}, --quick {QUICK_S:g})")
    p.add_argument("--cases", default=None, metavar="A,B,...",
                   help="only these cases (the baseline always runs); default all")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--json", default=None, metavar="FILE|-", help="also write the rows here")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="run folder (default runs/faults-<time>)")
    p.add_argument("--seed", type=int, default=0, help="road, noise and fault seed (default 0)")
    p.add_argument("--model", default=None, metavar="FILE",
                   help="controller model (npz from bench control --save-model); default: "
                   "identified offline into the run folder")
    p.add_argument("--jobs", type=int, default=2, metavar="N",
                   help="cases run at the same time after the baseline (1..4, default 2)")
    p.add_argument("--port", type=int, default=None, help="first udp port (cases count up)")
    p.add_argument("--no-realtime", action="store_true", help="no SCHED_FIFO for the nodes")
    p.set_defaults(func=run)


def select(names: str | None, all_cases: list[Case]) -> list[Case]:
    """The baseline plus the named cases, in campaign order; ``BenchError`` on a bad name."""
    if names is None:
        return all_cases
    known = {c.name: c for c in all_cases}
    wanted = [n.strip() for n in names.split(",") if n.strip()]
    bad = [n for n in wanted if n not in known]
    if bad or not wanted:
        raise BenchError(f"--cases {names!r}: expected names from {', '.join(known)}")
    return [c for c in all_cases if c.name == "baseline" or c.name in wanted]


def check_args(args: argparse.Namespace) -> float:
    """The road-test duration; ``BenchError`` naming a bad option."""
    duration = args.duration if args.duration is not None else (QUICK_S if args.quick else FULL_S)
    if not (math.isfinite(duration) and 1.0 <= duration <= 120.0):
        raise BenchError(f"--duration {duration!r}: expected 1 .. 120 s")
    if not 1 <= args.jobs <= 4:
        raise BenchError(f"--jobs {args.jobs}: expected 1 .. 4")
    if args.port is not None and not 1024 <= args.port <= 65000:
        raise BenchError(f"--port {args.port}: expected 1024 .. 65000")
    if args.model is not None and not Path(args.model).is_file():
        raise FileNotFoundError(f"--model {args.model}: no such file")
    output_file(args.json, "--json")  # before the campaign, not after it
    output_dir(args.out, "--out")
    return float(duration)


def offline_model(path: Path, seed: int) -> Path:
    """Identify the controller model offline (2-period multisine campaign) into ``path``."""
    from controller.excitation import multisine_plan
    from controller.session import ControllerSession, SessionConfig
    from sim.plant import Plant
    from sim.vehicle import resolve_vehicle
    from tools.offline import run_campaign

    vehicle = resolve_vehicle(None)
    session = ControllerSession(SessionConfig(nominal=vehicle.params),
                                multisine_plan(500.0, seed=seed, n_periods=2))
    run_campaign(session, Plant(vehicle, seed=seed + 1))
    return session.save_model(path)


def run(args: argparse.Namespace) -> int:
    duration = check_args(args)
    chosen = select(args.cases, cases(args.seed))
    if args.list:
        for c in chosen:
            print(f"{c.name}\t{c.rate}\t{c.controller_faults or c.plant_faults or ''}")
        return 0
    out = run_folder(args.out or f"runs/faults-{time.strftime('%Y%m%d-%H%M%S')}")
    quiet = args.json == "-"

    def show(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    t0 = time.monotonic()
    model = Path(args.model) if args.model else offline_model(out / "model.npz", args.seed)
    key_file = out / "auth.key"  # the campaign's key, shared by its nodes and its rig
    key_file.write_text(os.urandom(32).hex() + "\n", encoding="ascii")
    key_file.chmod(0o600)
    port = free_port(args.port)
    ctx = Context(out=out, model=model, key_file=key_file, duration=duration, seed=args.seed,
                  port=port, realtime=not args.no_realtime, show=show)
    show(f"bench faults: {len(chosen)} cases, {duration:g} s road tests, folder {out}")
    runs: list[CaseRun] = [run_case_retrying(ctx, chosen[0], port)]
    show(f"  {chosen[0].name}: {runs[0].wall_s:.1f} s")
    rest = chosen[1:]
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(run_case_retrying, ctx, c, port + 2 * (i + 1))
                   for i, c in enumerate(rest)]
        for f in futures:
            r = f.result()
            runs.append(r)
            show(f"  {r.case.name}: {r.wall_s:.1f} s" + (f" ({r.error})" if r.error else ""))
    rows: list[dict[str, Any]] = []
    base: dict[str, Any] | None = None
    for r in runs:
        row = figures(r, base)
        if r.case.name == "baseline":
            base = row
        rows.append(row)
    report = {"cases": rows, "duration_s": duration, "seed": args.seed, "model": str(model),
              "wall_s": round(time.monotonic() - t0, 1), "folder": str(out)}
    write_json(out / "faults.json", report)
    table = markdown(rows)
    (out / "faults.md").write_text(f"# bench faults ({duration:g} s road tests, seed "
                                   f"{args.seed})\n\n{table}", encoding="utf-8")
    if args.json:
        write_json(args.json, report)
    if not quiet:
        print(table, end="")
    failed = [r["case"] for r in rows if r["passed"] is False]
    skipped = [f"{r['case']} ({r['skipped']})" for r in rows if r["passed"] is None]
    ran = len(rows) - len(skipped)
    show(f"bench faults: {ran - len(failed)}/{ran} passed in {report['wall_s']} s"
         + (f"; failed: {', '.join(failed)}" if failed else "")
         + (f"; skipped: {', '.join(skipped)}" if skipped else "") + f"; {out / 'faults.json'}")
    return 1 if failed else 0
