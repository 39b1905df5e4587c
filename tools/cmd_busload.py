"""``bench busload``: the bus load the bench's traffic puts on a real CAN bus.

For each loop rate and bitrate: the periodic frames of the DBC (IMU, actuators, posts during the
campaign and their authentication tag, status, the authentication syncs) encoded with
representative values, their exact bits on the wire (stuffing included, :mod:`bridge.busload`)
and the worst case (every stuffable bit stuffed). A real bench should stay under ~70% so that
event frames and retransmissions still fit.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from bridge.busload import frame_bits, worst_case_classic_bits
from bridge.codec import Codec
from tools.checks import number

#: Loop-rate frames per tick: what each phase sends every tick.
TICK_FRAMES = {
    "closed loop": ("IMU_X", "IMU_Y", "IMU_Z", "ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR"),
    "campaign": ("IMU_X", "IMU_Y", "IMU_Z", "ACT_FL", "ACT_FR", "ACT_RL", "ACT_RR",
                 "POST_FL", "POST_FR", "POST_RL", "POST_RR", "AUTH_CTRL"),  # the posts' tag
}
FD_TICK_FRAMES = {"closed loop": ("PLANT_FD", "CTRL_FD"), "campaign": ("PLANT_FD", "CTRL_FD")}
STATUS = {"classic": ("PLANT_Status", "CTRL_Status"), "fd": ("PLANT_FD", "CTRL_Status")}
#: Authentication frames besides the posts' tags, Hz: each node's sync at 10 Hz, and the
#: plant's PLANT_Status tag (bridge.auth).
AUTH_HZ = {"classic": {"AUTH_PLANT": 20.0, "AUTH_CTRL": 10.0},
           "fd": {"AUTH_PLANT": 10.0, "AUTH_CTRL": 10.0}}


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "busload", help="bus load of the bench's traffic at given loop rates and bitrates",
        description=__doc__.splitlines()[0] if __doc__ else None,
    )
    p.add_argument("--rate", type=float, action="append", metavar="HZ",
                   help="loop rate (repeatable; default 500 and 1000)")
    p.add_argument("-b", "--bitrate", type=int, action="append", metavar="BIT/S",
                   help="classic / FD arbitration bitrate (repeatable; default 500k and 1M)")
    p.add_argument("--data-bitrate", type=int, default=2_000_000, metavar="BIT/S",
                   help="CAN FD data-phase bitrate (default 2000000)")
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.set_defaults(func=run)


def _sample(codec: Codec, name: str, rng: np.random.Generator) -> Any:
    """The message encoded with random in-range values (typical stuffing)."""
    message = codec.spec(name).message
    values: dict[str, float] = {}
    for sig in message.signals:
        if sig.name in ("CRC", "Counter") or sig.multiplexer_ids:
            continue
        lo = sig.minimum if sig.minimum is not None else 0.0
        hi = sig.maximum if sig.maximum is not None else 1.0
        values[sig.name] = round(float(rng.uniform(lo, hi)) / sig.scale) * sig.scale
    return codec.encode(name, values, clip=True)


def load_rows(rates: list[float], bitrates: list[int], data_bitrate: int) -> list[dict[str, Any]]:
    """Bus load (percent) per profile, phase, loop rate and bitrate."""
    rng = np.random.default_rng(0)
    rows: list[dict[str, Any]] = []
    for profile, codec, per_tick in (("classic", Codec(), TICK_FRAMES),
                                     ("fd", Codec(fd=True), FD_TICK_FRAMES)):
        frames = {n: _sample(codec, n, rng) for names in per_tick.values() for n in names}
        status = {n: _sample(codec, n, rng) for n in (*STATUS[profile], *AUTH_HZ[profile])}
        for phase, names in per_tick.items():
            for rate in rates:
                for bitrate in bitrates:
                    sent = [(frames[n], rate) for n in names]
                    sent += [(status[n], 10.0) for n in STATUS[profile] if n not in names]
                    sent += [(status[n], hz) for n, hz in AUTH_HZ[profile].items()]
                    exact = sum(r * frame_bits(m).time_s(bitrate, data_bitrate) for m, r in sent)
                    worst = (sum(r * worst_case_classic_bits(len(m.data)) / bitrate
                                 for m, r in sent) if profile == "classic" else None)
                    rows.append({
                        "profile": profile, "phase": phase, "rate_hz": rate,
                        "bitrate": bitrate,
                        "data_bitrate": data_bitrate if profile == "fd" else None,
                        "frames_per_tick": len(names), "load_percent": 100.0 * exact,
                        "worst_case_percent": None if worst is None else 100.0 * worst,
                    })
    return rows


def run(args: argparse.Namespace) -> int:
    rates = args.rate or [500.0, 1000.0]
    bitrates = args.bitrate or [500_000, 1_000_000]
    for r in rates:
        number(r, "--rate", lo=0.0, hi=100_000.0, unit="Hz")
    for b in bitrates:  # ISO 11898: nominal (arbitration) bitrate at most 1 Mbit/s
        number(b, "--bitrate", lo=0.0, hi=1_000_000.0, unit="bit/s")
    number(args.data_bitrate, "--data-bitrate", lo=0.0, hi=20_000_000.0, unit="bit/s")
    rows = load_rows(rates, bitrates, args.data_bitrate)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    table = Table(title="bus load of the bench traffic (exact stuffing; worst case for classic)")
    for col in ("profile", "phase", "loop (Hz)", "bitrate (bit/s)", "frames/tick", "load (%)",
                "worst (%)"):
        table.add_column(col, justify="right")
    for r in rows:
        rate = f"{r['bitrate'] / 1e3:g}k" + (f"/{r['data_bitrate'] / 1e6:g}M" if r["data_bitrate"]
                                                else "")
        worst = "" if r["worst_case_percent"] is None else f"{r['worst_case_percent']:.0f}"
        table.add_row(r["profile"], r["phase"], f"{r['rate_hz']:g}", rate,
                      str(r["frames_per_tick"]), f"{r['load_percent']:.0f}", worst)
    Console(file=sys.stdout, width=100).print(table)
    return 0
