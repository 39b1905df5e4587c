"""Run every benchmark (``make bench``), or those named: ``python -m bench_suite codec ident``."""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time

import bench_suite
from bench_suite import write_result


def main(argv: list[str]) -> int:
    names = sorted(
        m.name[: -len("_bench")]
        for m in pkgutil.iter_modules(bench_suite.__path__)
        if m.name.endswith("_bench")
    )
    wanted = argv or names
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        print(f"bench_suite: unknown benchmark(s) {unknown}; expected some of {names}",
              file=sys.stderr)
        return 2
    failed = 0
    for name in wanted:
        t0 = time.perf_counter()
        print(f"== {name}", flush=True)
        try:
            module = importlib.import_module(f"bench_suite.{name}_bench")
            result = module.run()
        except Exception as exc:  # one failing benchmark must not hide the others' results
            print(f"   FAILED: {type(exc).__name__}: {exc}", file=sys.stderr)
            failed += 1
            continue
        path = write_result(name, result)
        print(f"   {time.perf_counter() - t0:.1f} s -> {path}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
