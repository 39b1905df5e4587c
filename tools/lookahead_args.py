"""The look-ahead sensor's options (``bench sim``, ``bench simulate``): glue only."""

from __future__ import annotations

import argparse

from sim.lookahead import LookaheadConfig
from tools.errors import BenchError


def add_lookahead_options(p: argparse.ArgumentParser, sim: bool = True) -> None:
    """The sensor's settings (and, for ``bench sim``, ``--lookahead`` to fit it)."""
    d = LookaheadConfig()
    if sim:
        p.add_argument("--lookahead", action="store_true",
                       help="fit the look-ahead road sensor (LOOKAHEAD frames in road tests)")
    p.add_argument("--lookahead-distance", type=float, default=d.distance_m, metavar="M",
                   help=f"look-ahead distance ahead of the front wheels (default {d.distance_m:g})")
    p.add_argument("--lookahead-sigma", type=float, default=d.sigma_m, metavar="M",
                   help=f"look-ahead height noise std (default {d.sigma_m:g})")
    p.add_argument("--lookahead-dropout", type=float, default=d.dropout, metavar="P",
                   help=f"look-ahead dropout probability per sample (default {d.dropout:g})")
    p.add_argument("--lookahead-latency", type=float, default=d.latency_s, metavar="S",
                   help=f"look-ahead latency (default {d.latency_s:g})")


def lookahead_config(args: argparse.Namespace) -> LookaheadConfig:
    """The sensor's settings from the options, checked (BenchError names a bad one)."""
    try:
        return LookaheadConfig(args.lookahead_distance, args.lookahead_sigma,
                               args.lookahead_dropout, args.lookahead_latency).check()
    except ValueError as exc:
        raise BenchError(f"--lookahead-*: {exc}") from None
