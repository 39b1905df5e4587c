"""The long fuzz campaign (``make fuzz``): every hypothesis harness of ``tests/fuzz`` with a
share of ``--examples`` generated inputs, plus the atheris harnesses (decoder, log readers) when
atheris is installed. Prints and writes the report: inputs per harness and per target (the frame
decoder and each log format), exceptions that escaped, crashes, wall time; exits 1 on any crash
(an exception escaping the decoder or a ``bridge`` reader, a hang, or a failed harness).

Usage: ``.venv/bin/python tests/fuzz/run_fuzz.py --examples 100000 [--seed N] [--report F]``
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import random
import re
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
#: parametrized hypothesis tests in tests/fuzz: 6 decoder + 6 bridge.logs + 4 raw python-can
#: + 2 MCAP-record (each of those 2 feeds 3 targets)
HARNESSES = 18
#: python-can's own readers: what escapes them is recorded, not a crash (bridge.logs wraps them)
RECORDED_ONLY = "python-can "


def target_of(harness: str) -> str:
    """The target a harness exercises: ``codec`` or ``reader<ext>`` (``python-can ...`` as is)."""
    if harness.startswith("decode."):
        return "codec.decode"
    if harness.startswith("bridge.logs."):
        return "reader" + harness.removeprefix("bridge.logs").split()[0]
    if harness.startswith("mcap."):
        return "reader.mcap"
    return harness


def summarise(report: dict[str, Any]) -> tuple[dict[str, int], int]:
    """Inputs per target and the number of crashes (escapes from our code)."""
    targets: Counter[str] = Counter()
    for harness, n in report.get("inputs", {}).items():
        targets[target_of(harness)] += n
    crashes = sum(sum(kinds.values()) for h, kinds in report.get("escaped", {}).items()
                  if not h.startswith(RECORDED_ONLY))
    return dict(targets), crashes


def run_atheris(script: str, runs: int, corpus: Path | None) -> dict[str, Any]:
    """Run one atheris harness for ``runs`` inputs; its exit code, inputs done and seconds."""
    cmd = [sys.executable, str(HERE / script), f"-atheris_runs={runs}", "-print_final_stats=1",
           f"-artifact_prefix={HERE / 'crashes'}/atheris-"]  # a crash input lands here
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    if corpus is not None:
        cmd.append(str(corpus))
        env["ATHERIS_SEED_CORPUS"] = str(corpus)
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    done = re.findall(r"^Done (\d+) (?:runs )?in", proc.stderr, re.M)
    tail = proc.stderr.strip().splitlines()[-8:]
    out = {"runs": runs, "inputs": int(done[-1]) if done else 0, "exit": proc.returncode,
           "seconds": round(time.monotonic() - t0, 1)}
    if proc.returncode:
        out["stderr_tail"] = tail
    print(f"run_fuzz: atheris {script}: {out}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=100_000,
                    help="generated inputs in all, shared by the hypothesis harnesses")
    ap.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: random)")
    ap.add_argument("--atheris-runs", type=int, default=None,
                    help="runs of each atheris harness (default: --examples // 10; 0: off)")
    ap.add_argument("--report", type=Path, default=None, help="write the JSON report here")
    args = ap.parse_args(argv)
    if args.examples < 1:
        print(f"run_fuzz: --examples {args.examples}: expected >= 1", file=sys.stderr)
        return 2
    seed = random.SystemRandom().randrange(2**32) if args.seed is None else args.seed
    per = math.ceil(args.examples / HARNESSES)
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "fuzz.json"
        env = dict(os.environ, SUSPENSION_BENCH_FUZZ_EXAMPLES=str(per),
                   SUSPENSION_BENCH_FUZZ_REPORT=str(report_path))
        print(f"run_fuzz: {per} examples per harness, hypothesis seed {seed}", flush=True)
        rc = subprocess.call(
            [sys.executable, "-m", "pytest", str(HERE), "-q", "-p", "no:cacheprovider",
             f"--hypothesis-seed={seed}", "--timeout=0"], cwd=ROOT, env=env)
        report: dict[str, Any] = (json.loads(report_path.read_text())
                                  if report_path.exists() else {})
        report["hypothesis_seed"], report["pytest_exit"] = seed, rc
        report["examples_per_harness"] = per
        report["hypothesis_seconds"] = round(time.monotonic() - t0, 1)
        targets, crashes = summarise(report)
        runs = args.examples // 10 if args.atheris_runs is None else args.atheris_runs
        if runs and importlib.util.find_spec("atheris") is not None:
            dec = run_atheris("atheris_decoder.py", runs, None)
            rdr = run_atheris("atheris_readers.py", runs, Path(tmp) / "corpus")
            report["atheris"] = {"decoder": dec, "readers": rdr}
            targets["atheris codec.decode"] = dec["inputs"]
            targets["atheris readers (all formats)"] = rdr["inputs"]
            crashes += (dec["exit"] != 0) + (rdr["exit"] != 0)
        elif runs:
            report["atheris"] = "not installed"
    crashes += rc != 0 and crashes == 0  # a failed harness with nothing recorded is a crash too
    report["targets"] = targets
    report["crashes"] = crashes
    report["wall_seconds"] = round(time.monotonic() - t0, 1)
    report["load_average"] = [round(x, 2) for x in os.getloadavg()]
    text = json.dumps(report, indent=2)
    print(text)
    if args.report is not None:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        args.report.write_text(text + "\n")
    return 0 if crashes == 0 and rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
