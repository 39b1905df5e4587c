"""The plant's ``/plant/truth`` record, one a tick: its cost at each stage [us per record].

Three stages of a record's way into the MCAP: on the loop (build it from the plant's arrays and
hand it to :class:`bridge.mcap_proc.ProcessLog`, which only appends to a deque), in the node's
pump thread (pickled with a 5 ms batch of a 1 kHz plant: 5 ticks of 8 frames and a record), and
in the writer process (JSON into the MCAP, :class:`bridge.mcap_log.McapLogger`). Each is timed
for the named-field row the plant logs (:mod:`sim.truth`, ``log_row``) and, for comparison, for
the earlier record of arrays (``x[15], q[4], forces[4], imu[6]`` through ``log_record``), in one
run, interleaved, median of 7 repeats, in CPU time of the thread (``time.thread_time``: time
the shared host takes away is not counted; read the ratios).

``python -m bench_suite truth`` -> ``bench/results/truth.json``.
"""

from __future__ import annotations

import io
import pickle
import statistics
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from bench_suite import write_result
from bridge.mcap_log import McapLogger
from bridge.mcap_proc import ProcessLog
from sim.truth import TOPIC, TRUTH_FIELDS, truth_schema

N = 20_000
REPEATS = 7


class _Queue:
    """The part of :class:`ProcessLog` the loop touches: its deque."""

    def __init__(self) -> None:
        self._q: deque[tuple[Any, ...]] = deque()


def _arrays(seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (rng.normal(0, 1e-3, 19), rng.normal(0, 0.2, 4), rng.normal(0, 300, 4),
            rng.normal(0, 1, 6))


def _loop_old(log: Any, s: np.ndarray, q: np.ndarray, f: np.ndarray, y: np.ndarray,
              k: int) -> None:
    x = s[:15].copy()
    ProcessLog.log_record(log, "/plant/truth", {
        "tick": k, "t": k * 0.001, "x": x.tolist(), "q": q.tolist(), "forces": f.tolist(),
        "imu": y.tolist(), "mode": 2}, time.time_ns())


def _loop_new(log: Any, s: np.ndarray, q: np.ndarray, f: np.ndarray, y: np.ndarray,
              k: int) -> None:
    x = s[:15].tolist()
    ProcessLog.log_row(log, TOPIC, [k, k * 0.001, 2, *x, *q.tolist(), *f.tolist(),
                                    *y.tolist()], time.time_ns())


def _time_loop(fn: Callable[..., None]) -> float:
    s, q, f, y = _arrays()
    log = _Queue()
    t0 = time.thread_time()
    for k in range(N):
        fn(log, s, q, f, y, k)
    dt = time.thread_time() - t0
    return dt / N * 1e6


def _records(fn: Callable[..., None]) -> list[tuple[Any, ...]]:
    s, q, f, y = _arrays()
    log = _Queue()
    for k in range(N):
        fn(log, s, q, f, y, k)
    return list(log._q)


def _time_pickle(records: list[tuple[Any, ...]]) -> float:
    """Per-record cost of pickling batches of 5 ticks (8 frame tuples and a record each)."""
    frame = ("f", 1.797e9, 24, False, False, False, False, False, False, 8, bytes(8), None,
             "tx", None)
    batches = [[x for r in records[i:i + 5] for x in ([frame] * 8 + [r])]
               for i in range(0, len(records), 5)]
    frames_only = [[frame] * 40 for _ in batches]
    t0 = time.thread_time()
    for b in batches:
        pickle.dumps(b, protocol=pickle.HIGHEST_PROTOCOL)
    t1 = time.thread_time()
    for b in frames_only:
        pickle.dumps(b, protocol=pickle.HIGHEST_PROTOCOL)
    t2 = time.thread_time()
    return ((t1 - t0) - (t2 - t1)) / len(records) * 1e6


def _time_writer(records: list[tuple[Any, ...]], new: bool) -> float:
    with McapLogger(io.BytesIO(), flush_interval=None, chunk_size=8 << 20) as log:
        if new:
            log.declare_row(TOPIC, TRUTH_FIELDS, truth_schema())
        t0 = time.thread_time()
        for r in records:
            if new:
                log.log_row(r[1], r[2], r[3])
            else:
                log.log_record(r[1], r[2], r[3])
        return (time.thread_time() - t0) / len(records) * 1e6


def run() -> dict[str, Any]:
    recs = {"old": _records(_loop_old), "new": _records(_loop_new)}
    runs: dict[str, dict[str, list[float]]] = {
        v: {"loop": [], "pump_pickle": [], "writer": []} for v in recs}
    for _ in range(REPEATS):
        for v, fn in (("old", _loop_old), ("new", _loop_new)):
            runs[v]["loop"].append(_time_loop(fn))
            runs[v]["pump_pickle"].append(_time_pickle(recs[v]))
            runs[v]["writer"].append(_time_writer(recs[v], v == "new"))
    out: dict[str, Any] = {"n": N, "repeats": REPEATS}
    for v, stages in runs.items():
        out[v] = {k: round(statistics.median(x), 3) for k, x in stages.items()}
    out["ratio_new_over_old"] = {k: round(out["new"][k] / out["old"][k], 3)
                                 for k in out["new"]}
    for k in out["new"]:
        print(f"   {k:12s} old {out['old'][k]:7.2f} us  new {out['new'][k]:7.2f} us  "
              f"(x{out['ratio_new_over_old'][k]:.2f})")
    return out


if __name__ == "__main__":
    write_result("truth", run())
