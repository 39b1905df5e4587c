"""``bench report``: reproduce the paper's tables and figures, then the studies beyond it.

Runs the independent studies of :mod:`tools.report.plan` in parallel (offline lockstep,
seeded), then writes ``report.html`` (self-contained), ``report.md``, ``report.json`` (every
number of the tables) and ``figures/*.png`` into ``--out``. ``--from RUN_DIR`` takes Table 2
from a ``bench run`` folder's ``summary.json`` instead of the offline runs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from tools.checks import output_dir
from tools.errors import BenchError
from tools.report.executor import EXECUTORS, run_all


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "report", help="reproduce the paper's tables and figures and the studies beyond it",
        description="Runs the studies (in parallel) and writes report.html, report.md, "
                    "report.json and figures/*.png.",
    )
    p.add_argument("--out", default="report", metavar="DIR",
                   help="output folder (default ./report)")
    p.add_argument("--quick", action="store_true",
                   help="fewer speeds, classes and seeds, shorter campaigns (< 1 min)")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="parallel workers (default: the number of CPUs)")
    p.add_argument("--executor", default="process", choices=EXECUTORS,
                   help="process pool (default), or an installed dask/ray")
    p.add_argument("--from", dest="from_dir", default=None, metavar="RUN_DIR",
                   help="take Table 2 from a `bench run` folder's summary.json")
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # the tests' setting
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def load_run_summary(run_dir: str | Path) -> dict[str, Any]:
    """The Table 2 inputs of a ``bench run`` folder (``summary.json``), checked.

    Returns ``{"roads": {"bumpy": {"passive", "active"}, "iso-C": {...}}, "fit_percent",
    "source"}``.
    """
    path = Path(run_dir) / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"--from {str(run_dir)!r}: no summary.json in that folder")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{str(path)!r}: not valid JSON ({exc})") from None
    roads = data.get("roads") if isinstance(data, dict) else None
    if not isinstance(roads, dict):
        raise ValueError(f"{str(path)!r}: expected an object with 'roads'")
    out: dict[str, Any] = {}
    for want in ("bumpy", "iso-C"):
        key = next((k for k in roads if k == want or k.startswith(want)), None)
        if key is None:
            continue
        entry = roads[key]
        if not (isinstance(entry, dict) and isinstance(entry.get("passive"), dict)
                and isinstance(entry.get("active"), dict)):
            raise ValueError(f"{str(path)!r}: roads.{key}: expected 'passive' and 'active' "
                             "metric objects")
        out[want] = {"passive": entry["passive"], "active": entry["active"]}
    if not out:
        raise ValueError(f"{str(path)!r}: roads: expected 'bumpy' and/or 'iso-C', found "
                         f"{sorted(roads)}")
    ident = data.get("identification") or {}
    return {"roads": out, "fit_percent": ident.get("fit_percent"), "source": str(path)}


def run(args: argparse.Namespace) -> int:
    from tools.report.build import FigureStage, build_report
    from tools.report.plan import study_specs
    from tools.report.studies import run_study

    if args.jobs is not None and args.jobs < 1:
        raise BenchError(f"--jobs {args.jobs}: expected >= 1")
    run_summary = load_run_summary(args.from_dir) if args.from_dir else None
    output_dir(args.out, "--out")
    out = Path(args.out)
    t0 = time.perf_counter()
    specs = study_specs(quick=args.quick, tiny=args.tiny)
    jobs = args.jobs or os.cpu_count() or 1
    stage = FigureStage(out)
    results, wall = run_all(run_study, specs, jobs, args.executor, quiet=args.no_progress,
                            on_result=lambda i, res: stage.feed(specs[i]["id"], res))
    by_id = {s["id"]: r for s, r in zip(specs, results, strict=True)}
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    md, html_path = build_report(by_id, out, mode=mode, jobs=jobs, executor=args.executor,
                                 studies_s=wall, run_summary=run_summary, stage=stage)
    print(f"report: {html_path} and {md} ({len(specs)} studies, {mode}, {jobs} jobs, "
          f"{time.perf_counter() - t0:.1f} s)", file=sys.stdout)
    return 0
