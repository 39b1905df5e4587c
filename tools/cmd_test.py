"""``bench test SCENARIO.toml``: run a scenario file's steps on the bus and judge each road test.

The rig of ``bench run`` (the same node processes, ``--dut`` included) runs the steps of the
file (:mod:`tools.scenario`): a campaign or a saved model first, then the road tests in order;
each road test's metrics are the plant's ``PLANT_Result`` frames, checked against its pass
criteria. Prints one verdict line per test, writes ``scenario.json`` in the run folder and, with
``--junit FILE``, JUnit XML for CI. Exit code 0 only if every test passed; 1 if one failed or the
run broke off; 2 for a bad file or option.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from bridge.codec import Codec
from bridge.protocol import BenchCommand
from sim.vehicle import resolve_vehicle
from tools.checks import input_file, node_options, output_file
from tools.cmd_run import rig_bus, run_key, start_nodes, stop_nodes
from tools.dut import add_dut_arguments, result_metrics
from tools.errors import BenchError
from tools.rig import ChildCrashError, InterruptedRunError, Rig, bring_up, road_test
from tools.run_integrity import test_records
from tools.runfiles import (
    StopFlag,
    add_node_arguments,
    check_rate,
    read_json,
    run_folder,
)
from tools.scenario import load_scenario, verdicts, write_junit


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("test", help="run a scenario file (steps, pass criteria): "
                              "verdicts, JUnit XML")
    p.add_argument("scenario", help="scenario TOML file (e.g. scenarios/smoke.toml)")
    p.add_argument("--junit", default=None, metavar="FILE", help="write JUnit XML here")
    add_node_arguments(p)
    add_dut_arguments(p)
    p.add_argument("--out", default=None, metavar="DIR", help="run folder (default runs/<time>)")
    p.add_argument("--vehicle", default=None, metavar="FILE", help="vehicle (default paper_sedan)")
    p.add_argument("--start-timeout", type=float, default=60.0, metavar="S",
                   help="wait this long for the nodes to appear (default 60 s)")
    p.add_argument("--no-realtime", action="store_true", help="no SCHED_FIFO for the nodes")
    p.set_defaults(func=run)


def _run_args(args: argparse.Namespace, first: Any) -> argparse.Namespace:
    """What :func:`tools.cmd_run.start_nodes` and ``bring_up`` read, from the scenario."""
    extra = {"seed": 0, "lockstep_timeout": None, "plant_faults": None,
             "controller_faults": None, "no_auth": False, "auth_key_file": None,
             "model": first.path if first.kind == "model" else None,
             "campaign_periods": first.periods if first.kind == "campaign" else None}
    ns = argparse.Namespace(**{**extra, **vars(args)})
    ns.campaign = first.kind == "campaign"  # --dut controller: a campaign only if the file asks
    return ns


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    check_rate(args.rate)
    node_options(args)
    output_file(args.junit, "--junit")
    first = scenario.steps[0]
    rargs = _run_args(args, first)
    if rargs.model is not None:
        input_file(rargs.model, f"scenario {args.scenario}: model")
    nominal = resolve_vehicle(args.vehicle).params
    folder = run_folder(args.out)

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    stop = StopFlag().install()
    codec = Codec(node="RIG", fd=args.fd)
    key = run_key(rargs)  # both nodes ours: a new key; a device under test: none
    bus = rig_bus(args, codec, key)
    t0 = time.monotonic()
    procs, logs = start_nodes(rargs, folder, key)
    rig = Rig(bus, codec, procs, logs, stop, log)
    metrics: list[dict[str, Any] | None] = [None] * len(scenario.road_tests)
    tids: list[int | None] = [None] * len(scenario.road_tests)
    error: str | None = None
    try:
        log(f"bench test: {scenario.name} ({len(scenario.road_tests)} road tests) in {folder}")
        bring_up(rig, rargs, log)
        for i, step in enumerate(scenario.road_tests):
            tid = road_test(rig, step.road, step.speed, step.duration, step.seed, step.mode, log)
            metrics[i], tids[i] = result_metrics(rig.results[tid], nominal), tid
        rig.command(BenchCommand.stop)
    except (InterruptedRunError, ChildCrashError, BenchError) as exc:
        error = str(exc)
    finally:
        codes = stop_nodes(procs)
        bus.shutdown()
    # our plant ran (not --dut plant): it vouches for each test in its stats, or fails it
    records = (None if getattr(args, "dut", None) == "plant"
               else test_records(read_json(folder / "plant.json"), tids))
    results = verdicts(scenario, metrics, records)
    wall = time.monotonic() - t0
    for r in results:
        print(f"{'PASS' if r['passed'] else 'FAIL'}  {r['name']}"
              + "".join(f"\n      {c}" for c in r["checks"]))
    passed = sum(r["passed"] for r in results)
    print(f"{scenario.name}: {passed} of {len(results)} passed in {wall:.1f} s"
          + (f"; error: {error}" if error else ""))
    (folder / "scenario.json").write_text(json.dumps(
        {"scenario": scenario.name, "file": args.scenario, "results": results, "error": error,
         "exit_codes": codes, "wall_s": wall}, indent=2) + "\n", encoding="utf-8")
    if args.junit:
        write_junit(args.junit, scenario, results, wall, error)
    return 0 if passed == len(results) and error is None else 1
