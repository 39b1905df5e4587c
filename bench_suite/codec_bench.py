"""Codec speed: E2E-protected encode/decode against plain cantools on the same frames.

``python -m bench_suite.codec_bench`` prints the result and writes ``bench/results/codec.json``.
Times are the best of several repeats (this machine is shared); goals are judged as ratios:
``decode_ratio`` = Codec.decode / cantools ``Database.decode_message`` (goal <= 1.3), the same
for encode, and the absolute decode + E2E time (goal < 10 us per frame).
"""

from __future__ import annotations

import json
import time
import timeit
from collections.abc import Callable
from typing import Any

import can
import cantools

from bridge.busload import DEFAULT_BITRATE, DEFAULT_DATA_BITRATE, frame_bits
from bridge.codec import Codec
from bridge.dbc import DEFAULT_DBC

REPEATS = 15
FRAMES_PER_MESSAGE = 300


def _best_us(fn: Callable[[], object], n: int) -> float:
    """Microseconds per item of the fastest of REPEATS calls of ``fn`` (``n`` items each)."""
    return min(timeit.repeat(fn, number=1, repeat=REPEATS)) / n * 1e6


def _pair_us(a: Callable[[], object], b: Callable[[], object], n: int) -> tuple[float, float]:
    """Best per-item times (us) of ``a`` and ``b``, run alternately so load noise hits both."""
    best_a = best_b = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        a()
        t1 = time.perf_counter()
        b()
        t2 = time.perf_counter()
        best_a, best_b = min(best_a, t1 - t0), min(best_b, t2 - t1)
    return best_a / n * 1e6, best_b / n * 1e6


def _values(codec: Codec, name: str, i: int) -> dict[str, float]:
    """Mid-range values that vary per frame (periodic messages only: no multiplexing)."""
    msg = codec.spec(name).message
    out = {}
    for s in msg.signals:
        if s.name in ("CRC", "Counter"):
            continue
        lo, hi = float(s.minimum or 0), float(s.maximum or 0)
        out[s.name] = lo + (hi - lo) * ((i * 37 % 100) / 100.0)
    return out


def _profile(fd: bool) -> dict[str, Any]:
    codec = Codec(fd=fd)
    db = cantools.database.load_file(str(DEFAULT_DBC))
    assert isinstance(db, cantools.database.can.Database)
    names = codec.message_names(periodic=True)
    work = [(n, _values(codec, n, i)) for n in names for i in range(FRAMES_PER_MESSAGE)]
    plain_work = [(n, {**v, "CRC": 0, "Counter": i % 16}) for i, (n, v) in enumerate(work)]
    n = len(work)

    def codec_encode() -> None:
        for name, v in work:
            codec.encode(name, v)

    def cantools_encode() -> None:
        for name, v in plain_work:
            db.encode_message(name, v)

    frames = [codec.encode(name, v) for name, v in work]
    rx = Codec(fd=fd)

    def codec_decode() -> None:
        rx.reset_stats()
        for m in frames:
            rx.decode(m)

    def cantools_decode() -> None:
        for m in frames:
            db.decode_message(m.arbitration_id, m.data, decode_choices=False)

    enc, enc0 = _pair_us(codec_encode, cantools_encode, n)
    dec, dec0 = _pair_us(codec_decode, cantools_decode, n)
    assert rx.stats.messages[names[0]].crc_error == 0
    load = sum(
        frame_bits(codec.encode(name, _values(codec, name, 1))).time_s(
            DEFAULT_BITRATE, DEFAULT_DATA_BITRATE
        )
        / codec.cycle_time_s(name)
        for name in names
    )
    return {
        "messages": names,
        "frames": n,
        "codec_encode_us": enc,
        "cantools_encode_us": enc0,
        "encode_ratio": enc / enc0,
        "codec_decode_us": dec,
        "cantools_decode_us": dec0,
        "decode_ratio": dec / dec0,
        "decode_goal_met": dec < 10.0 and dec / dec0 <= 1.3,
        "periodic_bus_load": load,
        "bitrate": DEFAULT_BITRATE,
        "data_bitrate": DEFAULT_DATA_BITRATE if fd else None,
    }


def run() -> dict[str, Any]:
    """Benchmark both profiles; returns per-frame times (us), ratios and the periodic bus load."""
    from bridge import e2e

    payload = bytearray(8)
    state = e2e.data_id_state(0x1018)
    n = 20000

    def crc_only() -> None:
        for _ in range(n):
            e2e.e2e_crc(payload, state)

    return {
        "classic": _profile(False),
        "fd": _profile(True),
        "e2e_crc_8byte_us": _best_us(crc_only, n),
        "python_can": can.__version__,
        "cantools": cantools.__version__,
    }


if __name__ == "__main__":
    from bench_suite import write_result

    result = run()
    print(json.dumps(result, indent=2))
    print(f"-> {write_result('codec', result)}")
