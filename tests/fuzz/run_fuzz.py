"""The long fuzz campaign (``make fuzz``): every hypothesis harness of ``tests/fuzz`` with a
share of ``--examples`` generated inputs, plus the atheris decoder harness when atheris is
installed (``--atheris-runs``). Prints the report (inputs per harness, exceptions that escaped)
and exits 1 if any harness failed (a crash in the decoder or in ``bridge.logs``).

Usage: ``.venv/bin/python tests/fuzz/run_fuzz.py --examples 100000 [--seed N] [--report F]``
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import random
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
HARNESSES = 16  # parametrized hypothesis tests in tests/fuzz (6 decoder + 6 wrapper + 4 raw)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=100_000,
                    help="generated inputs in all, shared by the hypothesis harnesses")
    ap.add_argument("--seed", type=int, default=None, help="hypothesis seed (default: random)")
    ap.add_argument("--atheris-runs", type=int, default=None,
                    help="runs of the atheris decoder harness (default: --examples // 4; 0: off)")
    ap.add_argument("--report", type=Path, default=None, help="write the JSON report here")
    args = ap.parse_args(argv)
    if args.examples < 1:
        print(f"run_fuzz: --examples {args.examples}: expected >= 1", file=sys.stderr)
        return 2
    seed = random.SystemRandom().randrange(2**32) if args.seed is None else args.seed
    per = math.ceil(args.examples / HARNESSES)
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "fuzz.json"
        env = dict(os.environ, SUSPENSION_BENCH_FUZZ_EXAMPLES=str(per),
                   SUSPENSION_BENCH_FUZZ_REPORT=str(report_path))
        print(f"run_fuzz: {per} examples per harness, hypothesis seed {seed}", flush=True)
        rc = subprocess.call(
            [sys.executable, "-m", "pytest", str(HERE), "-q", "-p", "no:cacheprovider",
             f"--hypothesis-seed={seed}", "--timeout=0"], cwd=ROOT, env=env)
        report = json.loads(report_path.read_text()) if report_path.exists() else {}
    report["hypothesis_seed"], report["pytest_exit"] = seed, rc
    runs = args.examples // 4 if args.atheris_runs is None else args.atheris_runs
    if runs and importlib.util.find_spec("atheris") is not None:
        arc = subprocess.call([sys.executable, str(HERE / "atheris_decoder.py"),
                               f"-atheris_runs={runs}", "-print_final_stats=1"], cwd=ROOT,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)))
        report["atheris"] = {"runs": runs, "exit": arc}
        rc = rc or arc
    elif runs:
        report["atheris"] = "not installed"
    text = json.dumps(report, indent=2)
    print(text)
    if args.report is not None:
        args.report.write_text(text + "\n")
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
