"""Closed-loop timing over the udp bus: the bench's nodes against a bare two-process baseline.

Per rate (500 Hz and 1 kHz), in one call, under SCHED_FIFO where allowed:

- ``baseline``: two processes, one sends a frame per tick (:class:`bridge.clock.RealTimeClock`),
  the other answers each with four prebuilt frames at once (no decode, no compute): bare
  python-can ping-pong;
- ``plain``: the same job as the bench's nodes as a plain script (:mod:`bench_suite.plain_loop`:
  cantools and a table CRC-8, one Kalman update and LQR in numpy; no logging, no safety, no
  real-time priority); ``plain_rt``: the same script under SCHED_FIFO (on a loaded host the
  plain script's p99 is the host's, not the script's: ``ratios.vs_plain_rt``);
- ``closed_loop``: ``bench sim`` + ``bench control --model`` (an offline-identified model), an
  active ISO-C road test for the whole run, both nodes logging to MCAP (the rig that started
  the test leaves the bus, so two receivers as in the baseline);
- ``closed_loop_nolog``: the same without MCAP (what logging costs in deadline misses);
- ``host_floor``: first, the host's own wake-up latency per CPU, nothing of ours running
  (:mod:`bench_suite.host_floor_bench`): the floor under the misses and the p99s.

Reported: controller compute-and-send and plant round trip p50/p99/max (us), deadline misses,
and the ratios to both baselines with the goals (``ratios.goals_met``): controller p50 and p99
no worse than the plain script's, within 2x of the ping-pong's send (stretch), round trip p99
within 1.5x of the ping-pong's, misses <= 0.1 %. Length per run: ``LOOP_BENCH_S`` seconds
(default 60); rates: ``LOOP_BENCH_RATES`` (default 500,1000).
Must run under ``scripts/hostlocal`` (``make bench`` does).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from array import array
from pathlib import Path
from typing import Any

import can

from bench_suite.host_floor_bench import measure
from bench_suite.rig import command_road_test

ROOT = Path(__file__).resolve().parents[1]
RATES = (500.0, 1000.0)


def _duration() -> float:
    return float(os.environ.get("LOOP_BENCH_S", "60"))


def _rates() -> tuple[float, ...]:
    """``LOOP_BENCH_RATES`` (comma-separated Hz, e.g. ``1000``) or both rates."""
    text = os.environ.get("LOOP_BENCH_RATES", "")
    return tuple(float(r) for r in text.split(",")) if text else RATES


# -- baseline roles (run as ``python -m bench_suite.loop_bench ROLE RATE SECONDS PORT``) ------
def _role(role: str, rate: float, seconds: float, port: int) -> dict[str, Any]:
    from bridge.bus import open_bus
    from bridge.clock import RealTimeClock, percentiles_us
    from bridge.replay import realtime

    bus = open_bus("udp_multicast", port=port)
    out: dict[str, Any]
    with realtime(True) as rt:
        if role == "plant":
            clock = RealTimeClock(rate)
            sent_at: dict[int, float] = {}
            rtt = array("d")
            answers: dict[int, int] = {}

            def poll(timeout: float) -> None:
                msg = bus.recv(timeout)
                while msg is not None:
                    if msg.arbitration_id == 16:
                        seq = msg.data[0]
                        answers[seq] = answers.get(seq, 0) + 1
                        if answers[seq] == 4 and seq in sent_at:
                            rtt.append(msg.timestamp - sent_at.pop(seq))
                    msg = bus.recv(0.0)

            clock.start()
            n = int(seconds * rate)
            for k in range(n):
                clock.wait(poll)
                seq = k & 0xFF
                answers[seq] = 0
                bus.send(can.Message(arbitration_id=24, data=bytes([seq, 0, 0, 0, 0, 0, 0, 0]),
                                     is_extended_id=False))
                sent_at[seq] = time.time()
                clock.done()
            out = {"clock": clock.summary(), "round_trip_us": percentiles_us(rtt, (50, 99))}
        else:
            lat = array("d")
            end = time.monotonic() + seconds + 3.0
            frames = [can.Message(arbitration_id=16, data=bytes(8), is_extended_id=False)
                      for _ in range(4)]
            while time.monotonic() < end:
                msg = bus.recv(0.1)
                if msg is None or msg.arbitration_id != 24:
                    continue
                t0 = time.perf_counter()
                for f in frames:
                    f.data[0] = msg.data[0]
                    bus.send(f)
                lat.append(time.perf_counter() - t0)
            out = {"send_us": percentiles_us(lat, (50, 99))}
    bus.shutdown()
    out["sched_fifo"] = rt
    return out


def _baseline(rate: float, seconds: float, port: int) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "bench_suite.loop_bench"]
    ctrl = subprocess.Popen([*cmd, "controller", str(rate), str(seconds), str(port)], cwd=ROOT,
                            stdout=subprocess.PIPE, text=True)
    time.sleep(1.0)
    plant = subprocess.run([*cmd, "plant", str(rate), str(seconds), str(port)], cwd=ROOT,
                           capture_output=True, text=True, timeout=seconds + 60)
    c_out, _ = ctrl.communicate(timeout=30)
    p = json.loads(plant.stdout)
    c = json.loads(c_out)
    return {"controller_send_us": c["send_us"], "round_trip_us": p["round_trip_us"],
            "misses": p["clock"]["misses"], "ticks": p["clock"]["ticks"],
            "sched_fifo": p["sched_fifo"]}


def _plain(rate: float, seconds: float, port: int, rt: bool = False) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "bench_suite.plain_loop"]
    tail = ["rt"] if rt else []
    ctrl = subprocess.Popen([*cmd, "controller", str(rate), str(seconds), str(port), *tail],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    time.sleep(1.0)
    plant = subprocess.run([*cmd, "plant", str(rate), str(seconds), str(port), *tail],
                           cwd=ROOT, capture_output=True, text=True, timeout=seconds + 120)
    c_out, _ = ctrl.communicate(timeout=60)
    p, c = json.loads(plant.stdout), json.loads(c_out)
    return {"controller_send_us": c["send_us"], "round_trip_us": p["round_trip_us"],
            "misses": p["clock"]["misses"], "ticks": p["clock"]["ticks"],
            "crc_errors": c["crc_errors"], "sched_fifo": c["sched_fifo"]}


# -- the bench's nodes ------------------------------------------------------------------------
def _model(rate: float, folder: Path) -> Path:
    from controller.excitation import multisine_plan
    from controller.session import ControllerSession, SessionConfig
    from sim.plant import Plant
    from sim.vehicle import resolve_vehicle
    from tools.offline import run_campaign

    vehicle = resolve_vehicle(None)
    session = ControllerSession(SessionConfig(rate_hz=rate, nominal=vehicle.params),
                                multisine_plan(rate, n_periods=2))
    run_campaign(session, Plant(vehicle, rate_hz=rate))
    return session.save_model(folder / f"model_{rate:g}.npz")


def _closed_loop(rate: float, seconds: float, port: int, model: Path, folder: Path,
                 log: bool) -> dict[str, Any]:
    from bridge.codec import Codec

    tag = f"{rate:g}_{'log' if log else 'nolog'}"
    common = ["--rate", repr(rate), "--port", str(port), "--realtime"]
    mcap = (lambda name: ["--mcap", str(folder / f"{name}_{tag}.mcap"), "--mcap-decoded"]
            ) if log else (lambda name: [])
    cli = [sys.executable, "-m", "tools.cli"]
    p_stats, c_stats = folder / f"plant_{tag}.json", folder / f"ctrl_{tag}.json"
    p_err, c_err = folder / f"plant_{tag}.log", folder / f"ctrl_{tag}.log"
    with p_err.open("w") as pe, c_err.open("w") as ce:
        plant = subprocess.Popen([*cli, "sim", *common, *mcap("plant"), "--stats",
                                  str(p_stats)], cwd=ROOT, stderr=pe)
        ctrl = subprocess.Popen([*cli, "control", *common, *mcap("controller"), "--model",
                                 str(model), "--no-progress", "--plant-timeout", "10",
                                 "--stats", str(c_stats)], cwd=ROOT, stderr=ce)
    try:
        end = time.monotonic() + 180.0  # a loaded host imports slowly: both nodes up first
        while time.monotonic() < end and not all(" Hz (" in f.read_text()
                                                 for f in (p_err, c_err)):
            time.sleep(0.2)
        command_road_test(Codec(node="RIG"), port, min(seconds, 800.0))
        time.sleep(seconds)
    finally:
        for proc in (ctrl, plant):
            proc.send_signal(2)
        for proc in (ctrl, plant):
            try:
                proc.wait(120)  # the node writes what its log still holds
            except subprocess.TimeoutExpired:
                proc.kill()  # never leave a SCHED_FIFO node behind
                proc.wait()
    for stats, err in ((p_stats, p_err), (c_stats, c_err)):
        if not stats.exists():
            raise RuntimeError(f"{stats.name} not written: {err.read_text()[-400:]!r}")
    p, c = json.loads(p_stats.read_text()), json.loads(c_stats.read_text())
    return {"controller_us": c["latency_us_by_phase"].get("closed_loop_active",
                                                          c["latency_us"]),
            "round_trip_us": p["round_trip_us"], "misses": p["clock"]["misses"],
            "ticks": p["clock"]["ticks"], "misses_by_mode": p.get("misses_by_mode"),
            "jitter_us": p["clock"]["jitter_us"], "mcap": log,
            "mcap_max_backlog_items": {n: (s.get("mcap") or {}).get("max_backlog_items")
                                       for n, s in (("plant", p), ("controller", c))}}


def _ratios(base: dict[str, Any], plain: dict[str, Any], loop: dict[str, Any],
            nolog: dict[str, Any], rate: float) -> dict[str, Any]:
    def r(a: float | None, b: float | None) -> float | None:
        return None if not a or not b else a / b

    c, bs, ps = loop["controller_us"], base["controller_send_us"], plain["controller_send_us"]
    rt, brt, prt = loop["round_trip_us"], base["round_trip_us"], plain["round_trip_us"]
    miss = loop["misses"] / max(1, loop["ticks"])
    out = {
        "controller_p50_vs_plain": r(c["p50"], ps["p50"]),
        "controller_p99_vs_plain": r(c["p99"], ps["p99"]),
        "controller_p50_vs_baseline_send": r(c["p50"], bs["p50"]),
        "controller_p99_vs_baseline_send": r(c["p99"], bs["p99"]),
        "round_trip_p50_vs_plain": r(rt["p50"], prt["p50"]),
        "round_trip_p99_vs_plain": r(rt["p99"], prt["p99"]),
        "round_trip_p50_vs_baseline": r(rt["p50"], brt["p50"]),
        "round_trip_p99_vs_baseline": r(rt["p99"], brt["p99"]),
        "round_trip_p99_below_tick": rt["p99"] < 1e6 / rate,
        "miss_fraction": miss,
        "mcap_extra_misses": loop["misses"] - nolog["misses"],
    }
    out["goals_met"] = {
        "controller_le_plain": (out["controller_p50_vs_plain"] or 9) <= 1.0 and (
            out["controller_p99_vs_plain"] or 9) <= 1.0,
        "controller_within_2x_baseline": (out["controller_p50_vs_baseline_send"] or 9) <= 2 and (
            out["controller_p99_vs_baseline_send"] or 9) <= 2,
        "round_trip_within_1.5x": (out["round_trip_p99_vs_baseline"] or 9) <= 1.5,
        "misses_le_0.1pct": miss <= 1e-3,
        "mcap_no_extra_misses": loop["misses"] <= nolog["misses"]}
    return out


def _vs_plain(plain: dict[str, Any], loop: dict[str, Any]) -> dict[str, float | None]:
    """The bench's controller and round trip over a plain script's (p50, p99)."""
    out: dict[str, float | None] = {}
    for what, mine, theirs in (("controller", loop["controller_us"], plain["controller_send_us"]),
                               ("round_trip", loop["round_trip_us"], plain["round_trip_us"])):
        for q in ("p50", "p99"):
            a, b = mine.get(q), theirs.get(q)
            out[f"{what}_{q}"] = None if not a or not b else a / b
    return out


def run() -> dict[str, Any]:
    seconds = _duration()
    out: dict[str, Any] = {"seconds_per_run": seconds, "rates": {},
                           "load_avg_start": os.getloadavg()}
    port = 46000 + os.getpid() % 500
    out["host_floor"] = measure(min(10.0, seconds))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for rate in _rates():
            model = _model(rate, folder)
            base = _baseline(rate, seconds, port)
            plain = _plain(rate, seconds, port + 3)
            plain_rt = _plain(rate, seconds, port + 4, rt=True)
            loop = _closed_loop(rate, seconds, port + 1, model, folder, log=True)
            nolog = _closed_loop(rate, seconds, port + 2, model, folder, log=False)
            ratios = _ratios(base, plain, loop, nolog, rate)
            ratios["vs_plain_rt"] = _vs_plain(plain_rt, loop)
            out["rates"][f"{rate:g}"] = {"baseline": base, "plain": plain, "plain_rt": plain_rt,
                                         "closed_loop": loop, "closed_loop_nolog": nolog,
                                         "ratios": ratios}
            print(json.dumps({rate: out["rates"][f"{rate:g}"]["ratios"]}), flush=True)
    out["load_avg_end"] = os.getloadavg()
    return out


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] in ("plant", "controller"):
        print(json.dumps(_role(sys.argv[1], float(sys.argv[2]), float(sys.argv[3]),
                               int(sys.argv[4]))))
    else:
        from bench_suite import write_result

        result = run()
        print(f"-> {write_result('loop', result)}")
