"""Soak: the 1 kHz closed loop for a long time, memory flat, no latency growth, logs as expected.

``bench sim`` + ``bench control --model`` (a model identified offline, as in
:mod:`bench_suite.loop_bench`), real-time clock, SCHED_FIFO where allowed, both nodes logging to
MCAP, active ISO-C road tests of ``ROAD_S`` seconds commanded back to back by a rig that joins
the bus only to send each command. Length: ``SOAK_SECONDS`` (``make soak``: 1800; ``make bench``
and the default here: 60). Must run under ``scripts/hostlocal``.

Sampled every second: RSS of both node processes and their writers (``/proc/PID/status``), both
MCAP sizes, the load average, each process's main-thread CPU and run-queue wait
(``/proc/PID/schedstat``), the host's steal (``/proc/stat``); every 10 s the writers' RSS by
part (``/proc/PID/smaps``). Read back from the MCAPs afterwards, per window (a minute): the
plant's round trip (IMU sent -> fourth actuator frame received), the controller's latency
(IMU_Z received -> fourth actuator frame encoded), the plant's tick lateness and deadline misses
(from its ``/plant/truth`` record times: a tick whose work ended after the next tick's start),
records logged and bytes per record. The nodes' ``--stats`` give the whole-run totals the
reconstruction is checked against. Verdict: :mod:`bench_suite.soak_analysis`. Result:
``bench/results/soak.json``.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from array import array
from pathlib import Path
from typing import Any

import numpy as np

from bench_suite import soak_analysis as sa
from bench_suite.rig import command_road_test
from bench_suite.writer_bench import smaps_mb
from bridge.protocol import ACT, FrameId

ROOT = Path(__file__).resolve().parents[1]
RATE = 1000.0
STOP_TIMEOUT_S = 1200.0  # Ctrl-C to exit: the nodes first write what their logs still hold
ROAD_S = 30.0  # one road test; the plant's trace (for metrics) is freed at the next one
ACT_IDS = tuple(int(FrameId[n]) for n in ACT)
MEMBERS = ("plant", "plant_writer", "controller", "controller_writer")  # RSS sampled
SMAPS_EVERY_S = 10  # the writers' RSS split into C heap / anonymous / file pages this often
IMU_Z = int(FrameId.IMU_Z)
_ID = re.compile(rb'"id":(\d+)')
_DATA = re.compile(rb'"data":"([0-9a-f]*)"')
_TICK = re.compile(rb'"tick":(\d+)')


def _seconds() -> float:
    return float(os.environ.get("SOAK_SECONDS", "60"))


def _bits(name: str, signal: str) -> tuple[int, int]:
    """(start bit, mask) of a little-endian signal of the DBC."""
    from bridge.dbc import message_by_name

    sig = message_by_name(name).get_signal_by_name(signal)
    assert sig.byte_order == "little_endian"
    return sig.start, (1 << sig.length) - 1


def _field(data_hex: bytes, bits: tuple[int, int]) -> int:
    return (int.from_bytes(bytes.fromhex(data_hex.decode()), "little") >> bits[0]) & bits[1]


def _messages(path: Path) -> Any:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        for _, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            yield channel.topic, msg.log_time, msg.data


def _chunks(path: Path, t0_ns: int) -> tuple[list[float], list[int]]:
    """(first record time from t0 [s], bytes in the file) of every chunk of a finished MCAP."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    idx = [] if summary is None else summary.chunk_indexes
    return ([(c.message_start_time - t0_ns) / 1e9 for c in idx],
            [c.chunk_length + c.message_index_length for c in idx])


def scan_plant(path: Path, t0_ns: int) -> dict[str, Any]:
    """Round trips, tick lateness and record times from the plant's MCAP (times from t0)."""
    reply = _bits("ACT_FL", "ReplySeq")
    sent: dict[int, float] = {}
    answers: dict[int, int] = {}
    rtt_t, rtt, tick_t, rec_t = array("d"), array("d"), array("d"), array("d")
    ticks = array("q")
    frames = 0
    for topic, t_ns, data in _messages(path):
        t = (t_ns - t0_ns) / 1e9
        rec_t.append(t)
        if topic == "/plant/truth":
            m = _TICK.search(data)
            if m:
                k = int(m.group(1))
                ticks.append(k)
                tick_t.append(t)
                sent[k & 0xFF], answers[k & 0xFF] = t, 0
        elif topic == "/can/frames":
            frames += 1
            m = _ID.search(data)
            if m and int(m.group(1)) in ACT_IDS and b'"direction":"rx"' in data:
                d = _DATA.search(data)
                seq = _field(d.group(1), reply) if d else -1
                if seq in sent:
                    answers[seq] += 1
                    if answers[seq] == 4:
                        rtt_t.append(t)
                        rtt.append(t - sent[seq])
    return {"rtt_t": rtt_t, "rtt": rtt, "tick_t": tick_t, "ticks": ticks, "rec_t": rec_t,
            "frames": frames}


def scan_controller(path: Path, t0_ns: int) -> dict[str, Any]:
    """Controller latencies (IMU_Z received -> fourth ACT encoded) and record times."""
    seq_bits, reply = _bits("IMU_Z", "Seq"), _bits("ACT_FL", "ReplySeq")
    got: dict[int, float] = {}
    answers: dict[int, int] = {}
    lat_t, lat, rec_t = array("d"), array("d"), array("d")
    frames = 0
    for topic, t_ns, data in _messages(path):
        t = (t_ns - t0_ns) / 1e9
        rec_t.append(t)
        if topic != "/can/frames":
            continue
        frames += 1
        m, d = _ID.search(data), _DATA.search(data)
        if not m or not d:
            continue
        fid = int(m.group(1))
        if fid == IMU_Z and b'"direction":"rx"' in data:
            seq = _field(d.group(1), seq_bits)
            got[seq], answers[seq] = t, 0
        elif fid in ACT_IDS and b'"direction":"tx"' in data:
            seq = _field(d.group(1), reply)
            if seq in got:
                answers[seq] += 1
                if answers[seq] == 4:
                    lat_t.append(t)
                    lat.append(t - got[seq])
    return {"lat_t": lat_t, "lat": lat, "rec_t": rec_t, "frames": frames}


def _cpu_s(pid: int) -> list[float] | None:
    """``[on CPU, waiting for a CPU]`` seconds of process ``pid``'s main thread so far
    (``/proc/PID/schedstat``): a loop or writer starved of CPU shows as a growing wait."""
    try:
        run_ns, wait_ns = Path(f"/proc/{pid}/schedstat").read_text().split()[:2]
    except (OSError, ValueError):
        return None
    return [int(run_ns) / 1e9, int(wait_ns) / 1e9]


def _steal_s() -> float:
    """CPU seconds the hypervisor gave this VM's CPUs to others so far, all CPUs summed
    (``/proc/stat``, the eighth field of the ``cpu`` line)."""
    f = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    return int(f[8]) / os.sysconf("SC_CLK_TCK") if len(f) > 8 else 0.0


def _soak(seconds: float, folder: Path, port: int, model: Path) -> dict[str, Any]:
    common = ["--rate", repr(RATE), "--port", str(port), "--realtime"]
    cli = [sys.executable, "-m", "tools.cli"]
    paths = {n: folder / f"{n}.mcap" for n in ("plant", "controller")}
    stats = {n: folder / f"{n}.json" for n in ("plant", "controller")}
    errs = {n: (folder / f"{n}.err").open("w") for n in ("plant", "controller")}
    procs = {
        "plant": subprocess.Popen([*cli, "sim", *common, "--mcap", str(paths["plant"]),
                                   "--stats", str(stats["plant"])], cwd=ROOT,
                                  stderr=errs["plant"]),
        "controller": subprocess.Popen([*cli, "control", *common, "--mcap",
                                        str(paths["controller"]), "--model", str(model),
                                        "--no-progress", "--stats", str(stats["controller"])],
                                       cwd=ROOT, stderr=errs["controller"]),
    }
    samples: dict[str, list[Any]] = {"t": [], "load1": [], "steal_s": [],
                                     **{f"rss_{n}": [] for n in MEMBERS},
                                     **{f"cpu_{n}": [] for n in MEMBERS},
                                     **{f"size_{n}": [] for n in procs},
                                     **{f"smaps_{n}_writer": [] for n in procs}}
    writers: dict[str, int] = {}
    from bridge.codec import Codec

    rig = Codec(node="RIG")
    tests = 0
    try:
        command_road_test(rig, port, ROAD_S, wait_ready=True)
        tests += 1
        t0 = time.monotonic()
        t0_ns = time.time_ns()
        next_cmd = t0 + ROAD_S + 1.0
        while (now := time.monotonic()) < t0 + seconds:
            samples["t"].append(now - t0)
            samples["load1"].append(os.getloadavg()[0])
            samples["steal_s"].append(_steal_s())
            for n, p in procs.items():
                if n not in writers:  # the node's MCAP writer process (bridge.mcap_proc)
                    kids = sa.child_pids(p.pid)
                    if kids:
                        writers[n] = kids[0]
                samples[f"rss_{n}"].append(sa.read_rss_mb(p.pid))
                samples[f"rss_{n}_writer"].append(sa.read_rss_mb(writers[n]) if n in writers
                                                  else None)
                samples[f"size_{n}"].append(paths[n].stat().st_size if paths[n].exists()
                                            else 0)
                samples[f"cpu_{n}"].append(_cpu_s(p.pid))
                samples[f"cpu_{n}_writer"].append(_cpu_s(writers[n]) if n in writers else None)
                if n in writers and len(samples["t"]) % SMAPS_EVERY_S == 1:
                    with contextlib.suppress(OSError):
                        samples[f"smaps_{n}_writer"].append({"t": now - t0,
                                                             **smaps_mb(writers[n])})
                if p.poll() is not None:
                    raise RuntimeError(f"soak: {n} node exited early ({p.returncode}); see "
                                       f"its stderr: {folder / (n + '.err')}")
            if now >= next_cmd:
                command_road_test(rig, port, ROAD_S, wait_ready=False)
                tests += 1
                next_cmd = now + ROAD_S + 1.0
            time.sleep(max(0.0, 1.0 - (time.monotonic() - now)))
    finally:
        stopped = time.monotonic()
        for p in procs.values():
            p.send_signal(2)
        exit_s: dict[str, float | None] = {}
        for n, p in procs.items():  # a node exits once its MCAP backlog is written
            try:
                p.wait(max(1.0, STOP_TIMEOUT_S - (time.monotonic() - stopped)))
                exit_s[n] = round(time.monotonic() - stopped, 1)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
                exit_s[n] = None
        for f in errs.values():
            f.close()
        # kept for a failed run (run() saves it): what each process did up to the failure
        (folder / "samples.json").write_text(json.dumps(samples))
    if None in exit_s.values():
        raise RuntimeError(f"soak: node(s) still writing their MCAP {STOP_TIMEOUT_S:g} s after "
                           f"Ctrl-C, killed: {exit_s}")
    return {"samples": samples, "t0_ns": t0_ns, "road_tests": tests, "exit_s": exit_s,
            "paths": paths,
            "stats": {n: json.loads(s.read_text()) for n, s in stats.items()}}


def _memory(t: list[float], rss: list[float | None], warm: float) -> dict[str, Any]:
    """RSS slope and figures of one process; samples before it appeared (None) left out."""
    pairs = [(ti, x) for ti, x in zip(t, rss, strict=True) if x is not None]
    if not pairs:
        return {"slope_mb_per_hour": None, "rss_mb_first": None, "rss_mb_last": None,
                "rss_mb_max": None}
    ts, xs = [p[0] for p in pairs], [p[1] for p in pairs]
    return {"slope_mb_per_hour": sa.slope_per_hour(ts, xs, warm), "rss_mb_first": xs[0],
            "rss_mb_last": xs[-1], "rss_mb_max": max(xs)}


def analyse(seconds: float, raw: dict[str, Any]) -> dict[str, Any]:
    """Per-window figures and the verdict of one soak run (see the module docstring)."""
    s, t0_ns, st = raw["samples"], raw["t0_ns"], raw["stats"]
    plant = scan_plant(raw["paths"]["plant"], t0_ns)
    ctrl = scan_controller(raw["paths"]["controller"], t0_ns)
    width, warm = sa.window_s(seconds), sa.warmup_s(seconds)
    late = sa.lateness(plant["tick_t"], plant["ticks"], 1.0 / RATE)
    miss_t = [t for t, x in zip(plant["tick_t"], late, strict=True) if x > 1.0 / RATE]
    memory = {n: _memory(s["t"], s[f"rss_{n}"], warm) for n in MEMBERS}
    lat = {"plant_round_trip": sa.windowed(plant["rtt_t"], plant["rtt"], width, seconds),
           "controller_latency": sa.windowed(ctrl["lat_t"], ctrl["lat"], width, seconds),
           "plant_tick_lateness": sa.windowed(plant["tick_t"], late, width, seconds)}
    logs: dict[str, Any] = {}
    for n, scan in (("plant", plant), ("controller", ctrl)):
        path = raw["paths"][n]
        size = path.stat().st_size
        chunk_t, chunk_b = _chunks(path, t0_ns)
        bpr = sa.bytes_per_record_windows(chunk_t, chunk_b, scan["rec_t"], width, seconds)
        lag = sa.log_lag_s(s["t"], s[f"size_{n}"], scan["rec_t"], size)
        node = st[n]
        expected_frames = sum(node["frames"]["sent"].values()) + node["rx_frames"]
        logs[n] = {"bytes": size, "records": len(scan["rec_t"]), "frames": scan["frames"],
                   "frames_expected_from_stats": expected_frames,
                   "frames_lost": max(0, expected_frames - scan["frames"]),
                   "bytes_per_record": round(size / max(1, len(scan["rec_t"])), 2),
                   "bytes_per_frame": round(size / max(1, scan["frames"]), 2),
                   "bytes_per_record_per_window": bpr,
                   "bytes_per_record_last_over_first": sa.first_last_ratio(bpr),
                   "lag_s_max": round(float(lag.max()), 2) if lag.size else 0.0,
                   "lag_s_end": round(float(lag[-1]), 2) if lag.size else 0.0}
    clock = st["plant"]["clock"]
    check = {"seconds_from_ctrl_c_to_exit": raw["exit_s"],
             "road_tests_commanded": raw["road_tests"],
             "road_test_results": len(st["plant"].get("results", [])),  # a slow plant may
             # still be in a test when the next command comes (it restarts; no result)
             "misses_from_stats": clock["misses"], "misses_from_mcap": len(miss_t),
             "misses_by_mode_from_stats": st["plant"].get("misses_by_mode"),
             "slips_from_stats": clock.get("slips"),
             "ticks_from_stats": clock["ticks"], "truth_ticks_in_mcap": len(plant["ticks"]),
             "round_trip_us_from_stats": st["plant"]["round_trip_us"],
             "controller_latency_us_from_stats": st["controller"]["latency_us"]}
    result = {
        "seconds": seconds, "rate_hz": RATE, "road_test_s": ROAD_S, "window_s": width,
        "warmup_s": warm, "load1_mean": round(float(np.mean(s["load1"])), 2),
        "load1_max": round(float(np.max(s["load1"])), 2), "cpus": os.cpu_count(),
        "memory": memory, "latency": {k: v.as_dict() for k, v in lat.items()},
        "misses_per_window": sa.counts_per_window(miss_t, width, seconds),
        "totals": check, "logs": logs,
        "rss_samples": {"t": s["t"][::10], **{n: s[f"rss_{n}"][::10] for n in MEMBERS}},
        # main threads' share of a core on CPU / waiting for one; the host's steal, % of a core
        "cpu": {n: sa.cpu_shares(s["t"], s[f"cpu_{n}"]) for n in MEMBERS},
        "writer_rss_parts": {n: sa.rss_parts(s[f"smaps_{n}_writer"], warm) for n in ("plant",
                                                                               "controller")},
        "host_steal_pct": sa.steal_pct(s["t"], s["steal_s"]),
    }
    ratios = {k: sa.first_last_ratio(v.p99_us) for k, v in lat.items()
              if k != "plant_tick_lateness"}
    result["p99_last_over_first"] = ratios
    result["verdict"] = sa.verdict(
        {n: m["slope_mb_per_hour"] for n, m in memory.items()}, ratios,
        {n: lg["bytes_per_record_last_over_first"] for n, lg in logs.items()},
        {n: lg["frames_lost"] for n, lg in logs.items()},
        {n: lg["lag_s_end"] for n, lg in logs.items()})
    return result


def run() -> dict[str, Any]:
    from bench_suite.loop_bench import _model

    seconds = _seconds()
    if not seconds >= 10:
        raise ValueError(f"SOAK_SECONDS={seconds!r}: expected at least 10 s")
    port = 47000 + os.getpid() % 500
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        try:
            raw = _soak(seconds, folder, port, _model(RATE, folder))
        except Exception as exc:
            keep = ROOT / "bench" / "results" / "soak-failed"
            keep.mkdir(parents=True, exist_ok=True)
            for f in (*folder.glob("*.err"), *folder.glob("*.json")):
                shutil.copy2(f, keep / f.name)
            raise RuntimeError(f"{exc} (the nodes' stderr, stats and the samples are kept in "
                               f"{keep})") from None
        result = analyse(seconds, raw)
    print(json.dumps({"verdict": result["verdict"], "memory": result["memory"],
                      "p99_last_over_first": result["p99_last_over_first"]}), flush=True)
    return result


if __name__ == "__main__":
    from bench_suite import write_result

    print(f"-> {write_result('soak', run())}")
