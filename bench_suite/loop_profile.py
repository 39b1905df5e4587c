"""Where a node's loop spends its time: perf_counter spans around each stage of one node.

``python -m bench_suite.loop_profile controller|plant [--rate HZ] [--seconds S] [--no-mcap]
[--json FILE]`` (under ``scripts/hostlocal``) runs the profiled node in this process through
``tools.cli`` with the stages' methods wrapped in timers, the other node as a ``bench sim`` /
``bench control --model`` process, SCHED_FIFO where allowed, and an active ISO C road test
commanded by a rig process that then leaves the bus (the set-up of ``loop_bench``).

Per tick (plant: from one ``clock.done`` to the next; controller: from the end of one answered
sample's frame to the next) every stage's exclusive time is summed; the table gives p50 and p99
of those sums in microseconds. ``wait`` (blocked in ``select`` or spinning for the deadline) is
idle, not cost. Each timed call costs ~0.3-1 us more (``ticks.timer_cost_us``, measured at the
end; ``ticks.timed_calls_p50`` calls a tick), most of it counted in the enclosing stage.

Written by hand: py-spy and cProfile give shares of the CPU, not a per-tick distribution.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
WARMUP_TICKS = 1000


class Spans:
    """Exclusive time per stage, summed over a tick, kept per tick (seconds)."""

    def __init__(self) -> None:
        self.acc: dict[str, float] = defaultdict(float)
        self.calls = 0  # timed calls in the current tick
        self.stack = [0.0]
        self.ticks: list[dict[str, float]] = []
        self.main = threading.get_ident()

    def wrap(self, owner: Any, attr: str, stage: str,
             after: Callable[[Any, Any], None] | None = None) -> None:
        """Time ``owner.attr`` (a class or module attribute) as ``stage``; ``after(args, out)``
        runs after it, outside the span."""
        fn = getattr(owner, attr)
        acc, stack, pc, main = self.acc, self.stack, time.perf_counter, self.main

        def timed(*a: Any, **k: Any) -> Any:
            if threading.get_ident() != main:
                return fn(*a, **k)
            stack.append(0.0)
            self.calls += 1
            t0 = pc()
            try:
                out = fn(*a, **k)
            finally:
                dt = pc() - t0
                child = stack.pop()
                acc[stage] += dt - child
                stack[-1] += dt
            if after is not None:
                after(a, out)
            return out

        setattr(owner, attr, timed)

    def flush(self) -> None:
        """End of a tick: keep its sums, start the next."""
        self.ticks.append({**self.acc, "calls": self.calls})
        self.acc.clear()
        self.calls = 0

    def table(self, skip: int = WARMUP_TICKS) -> dict[str, dict[str, float]]:
        """``{stage: {"p50": us, "p99": us}}`` per tick, plus ``busy`` (all but ``wait``)."""
        rows = self.ticks[skip:]
        stages = sorted({s for r in rows for s in r})
        out: dict[str, dict[str, float]] = {}

        def pct(xs: list[float]) -> dict[str, float]:
            xs = sorted(xs)
            n = len(xs)
            return {"p50": round(xs[n // 2] * 1e6, 1),
                    "p99": round(xs[min(n - 1, int(0.99 * n))] * 1e6, 1)}

        if not rows:
            return out
        for s in stages:
            if s != "calls":
                out[s] = pct([r.get(s, 0.0) for r in rows])
        out["busy"] = pct([sum(v for k, v in r.items() if k not in ("wait", "calls"))
                           for r in rows])
        calls = sorted(r["calls"] for r in rows)
        out["ticks"] = {"n": len(rows), "timed_calls_p50": calls[len(calls) // 2],
                        "timer_cost_us": round(timer_cost() * 1e6, 2)}
        return out


def timer_cost(n: int = 20_000) -> float:
    """Seconds a timed call costs more than the bare call (a no-op, best of 3)."""

    class _Probe:
        @staticmethod
        def noop() -> None:
            return None

    bare = _Probe.noop
    sp = Spans()
    sp.wrap(_Probe, "noop", "probe")
    best = float("inf")
    for _ in range(3):
        t0 = time.thread_time()
        for _ in range(n):
            bare()
        t1 = time.thread_time()
        for _ in range(n):
            _Probe.noop()
        best = min(best, (time.thread_time() - t1) - (t1 - t0))
    return max(0.0, best / n)


def _wrap_common(sp: Spans) -> None:
    import select as select_module

    import can.interfaces.udp_multicast.bus as udp

    from bridge.bus import NodeBus
    from bridge.codec import Codec
    from bridge.fastenc import FastEncoder
    from bridge.gcwatch import GcPacer
    from bridge.latency import Durations
    from bridge.mcap_proc import ProcessLog

    class _Select:  # the udp bus's ``select`` module, with select() timed as idle
        select = staticmethod(select_module.select)

    udp.select = _Select  # type: ignore[assignment]
    sp.wrap(_Select, "select", "wait")
    sp.wrap(NodeBus, "recv", "receive")
    sp.wrap(NodeBus, "send", "send")
    sp.wrap(Codec, "decode", "decode + E2E")
    sp.wrap(FastEncoder, "encode", "encode")
    for name in ("log_frame", "log_tx", "log_event", "log_record"):
        sp.wrap(ProcessLog, name, "log hand-off")
    sp.wrap(Durations, "append", "bookkeeping")
    sp.wrap(GcPacer, "poll", "gc")


def _wrap_controller(sp: Spans) -> None:
    from controller.frames import ControllerFrames
    from controller.node import ControllerNode
    from controller.session import ControllerSession

    _wrap_common(sp)
    sp.wrap(ControllerSession, "on_sample", "session (KF + LQR)")
    sp.wrap(ControllerFrames, "answer", "encode")
    sp.wrap(ControllerFrames, "sample", "bookkeeping")
    sp.wrap(ControllerNode, "_housekeeping", "bookkeeping")
    seen = [0]

    def after(args: Any, _out: Any) -> None:
        node = args[0]
        if node.samples != seen[0] and len(sp.stack) == 1:
            seen[0] = node.samples
            sp.flush()

    sp.wrap(ControllerNode, "_handle", "bookkeeping", after)


def _wrap_plant(sp: Spans) -> None:
    from bridge.clock import RealTimeClock
    from sim.frames import PlantFrames
    from sim.node import PlantNode
    from sim.plant import Plant

    _wrap_common(sp)
    sp.wrap(Plant, "tick", "physics")
    sp.wrap(PlantFrames, "tick", "encode")
    for name in ("_forces", "_road_input"):
        sp.wrap(PlantNode, name, "forces + safety")
    for name in ("tick", "_handle", "poll", "_apply_pending"):
        sp.wrap(PlantNode, name, "bookkeeping")
    sp.wrap(RealTimeClock, "wait", "wait")
    sp.wrap(RealTimeClock, "done", "bookkeeping", lambda _a, _o: sp.flush())


def _peer(role: str, common: list[str], folder: Path, model: Path, mcap: bool) -> subprocess.Popen:
    cli = [sys.executable, "-m", "tools.cli"]
    log = ["--mcap", str(folder / f"{role}.mcap")] if mcap else []
    stats = ["--stats", str(folder / f"{role}.json")]
    err = (folder / f"{role}.log").open("w")  # the child's stderr
    if role == "plant":
        return subprocess.Popen([*cli, "sim", *common, *log, *stats], cwd=ROOT, stderr=err)
    return subprocess.Popen([*cli, "control", *common, *log, *stats, "--model", str(model),
                             "--no-progress", "--plant-timeout", "10"], cwd=ROOT, stderr=err)


def profile(node: str, rate: float, seconds: float, mcap: bool = True,
            extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """Profile ``node`` (``"plant"`` or ``"controller"``) for ``seconds`` at ``rate`` Hz."""
    from bench_suite.loop_bench import _model
    from tools.cli import main

    port = 45000 + os.getpid() % 500
    sp = Spans()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cached = Path(tempfile.gettempdir()) / f"loop_profile_model_{rate:g}.npz"
        model = cached if cached.exists() else _model(rate, folder).replace(cached)
        (_wrap_plant if node == "plant" else _wrap_controller)(sp)
        common = ["--rate", repr(rate), "--port", str(port), "--realtime", *extra]
        peer = _peer("controller" if node == "plant" else "plant", common, folder, model, mcap)
        peer_log = folder / f"{'controller' if node == 'plant' else 'plant'}.log"
        end = time.monotonic() + 120.0  # a loaded host takes long to import
        while " Hz (" not in peer_log.read_text() and time.monotonic() < end:
            time.sleep(0.2)
        rig = subprocess.Popen([sys.executable, "-c",
                                "import sys; from bench_suite.rig import command_road_test;"
                                "from bridge.codec import Codec;"
                                f"command_road_test(Codec(node='RIG'), {port}, {seconds + 30})"],
                               cwd=ROOT)
        me = ["sim"] if node == "plant" else ["control", "--model", str(model), "--no-progress",
                                               "--plant-timeout", "10"]
        log = ["--mcap", str(folder / f"{node}.mcap")] if mcap else []
        stats = folder / f"{node}.json"
        timer = threading.Timer(seconds + 3.0, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        try:
            rc = main([*me, *common, *log, "--stats", str(stats)])
        finally:
            timer.cancel()
            peer.send_signal(signal.SIGINT)
            try:
                peer.wait(60)
            except subprocess.TimeoutExpired:
                peer.kill()
            rig.wait(60)
        own = json.loads(stats.read_text())
        peer_text = peer_log.read_text()
    lat = (own.get("latency_us_by_phase", {}).get("closed_loop_active")
           if node == "controller" else own.get("round_trip_us"))
    return {"node": node, "rate_hz": rate, "seconds": seconds, "mcap": mcap, "exit_code": rc,
            "stages_us": sp.table(), "node_latency_us": lat,
            "clock": own.get("clock"), "load_avg": os.getloadavg(),
            "peer_exit_code": peer.returncode, "peer_stderr_tail": peer_text[-600:]}


def markdown(result: dict[str, Any]) -> str:
    """The stage table of one :func:`profile` result."""
    lines = ["| stage | p50 (us) | p99 (us) |", "|---|---|---|"]
    for name, v in result["stages_us"].items():
        if "p50" in v:
            lines.append(f"| {name} | {v['p50']:g} | {v['p99']:g} |")
    return "\n".join(lines)


def main_cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench_suite.loop_profile")
    p.add_argument("node", choices=("plant", "controller"))
    p.add_argument("--rate", type=float, default=500.0)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--no-mcap", action="store_true")
    p.add_argument("--json", default=None, metavar="FILE")
    args, extra = p.parse_known_args(argv)
    result = profile(args.node, args.rate, args.seconds, not args.no_mcap, tuple(extra))
    print(markdown(result))
    print(json.dumps({k: result[k] for k in ("node_latency_us", "clock", "load_avg",
                                             "peer_exit_code", "peer_stderr_tail")}))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main_cli())
