"""``bench plot LOG SIGNAL...``: plot decoded signals of a CAN log, in the manner of
``cantools plot``.

SIGNAL is ``MESSAGE.SIGNAL`` or ``SIGNAL``, with shell wildcards (``IMU_Z.AccelZ``,
``ACT_*.Force``, ``*Rate``; a wildcard leaves out the E2E ``CRC`` and ``Counter`` signals, which
only their own name selects), optionally ``:FMT`` with a matplotlib format (``AccelZ:r.``). A
``-`` between signals starts a new subplot below; all subplots share the time axis (seconds from
the log's first frame). Each y axis carries the DBC unit; signals with DBC choices get their
names as ticks. ``-o FILE`` writes the figure (PNG, SVG or PDF by its extension); without it a
window opens (when matplotlib has an interactive backend).

Frames of the bench's own messages are checked as the nodes check them (:class:`bridge.codec.Codec`:
E2E CRC and length); frames failing the check are left out and counted. Other DBCs are decoded
by cantools as they are. The log is read by :func:`bridge.logs.iter_frames` (every format the
bench reads); a damaged log is plotted up to the damage, with a note.
"""

from __future__ import annotations

import argparse
import fnmatch
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.codec import Codec
from bridge.dbc import E2E_SIGNALS
from bridge.logs import LogReadReport, iter_frames, log_format
from tools.checks import input_file, output_file
from tools.cmd_decode import load_dbc
from tools.errors import BenchError

DEFAULT_DBC = Path(__file__).resolve().parents[1] / "dbc" / "suspension.dbc"
NEW_SUBPLOT = "-"
_WILD = re.compile(r"[*?\[]")


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plot", help="plot decoded signals of a CAN log (as cantools plot)",
        description="Plot signals of a CAN log decoded through the DBC. SIGNAL: MESSAGE.SIGNAL "
        "or SIGNAL, wildcards allowed, optional :FMT (matplotlib); '-' starts a new subplot.")
    p.add_argument("log", help="log file (.mcap .log .asc .blf .trc .csv)")
    p.add_argument("signals", nargs="+", metavar="SIGNAL",
                   help="e.g. IMU_Z.AccelZ 'ACT_*.Force' - 'PLANT_Status.Mode'")
    p.add_argument("-o", "--output", default=None, metavar="FILE",
                   help="write the figure here (.png .svg .pdf) instead of opening a window")
    p.add_argument("--dbc", default=str(DEFAULT_DBC), help="DBC file (default dbc/suspension.dbc)")
    p.add_argument("--start", type=float, default=None, metavar="S",
                   help="from S seconds after the first frame")
    p.add_argument("--stop", type=float, default=None, metavar="S",
                   help="up to S seconds after the first frame")
    p.add_argument("--title", default=None, help="figure title (default the log's name)")
    p.set_defaults(func=run)


@dataclass
class Series:
    """One signal's samples: times [s from the log's first frame] and values [its DBC unit]."""

    message: str
    signal: str
    unit: str
    choices: dict[int, str]
    fmt: str = ""
    t: list[float] = field(default_factory=list)
    y: list[float] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.message}.{self.signal}"


@dataclass
class PlotData:
    """What :func:`collect` read: subplots of series, and what it left out."""

    subplots: list[list[Series]]
    frames: int = 0
    rejected: int = 0  # bench frames failing the E2E/length check
    start_time: float | None = None  # timestamp of the log's first frame [s]


def parse_signals(items: list[str]) -> list[list[tuple[str, str]]]:
    """``[[(pattern, fmt), ...], ...]``: one list per subplot (``-`` separates them)."""
    groups: list[list[tuple[str, str]]] = [[]]
    for item in items:
        if item == NEW_SUBPLOT:
            groups.append([])
            continue
        pattern, _, fmt = item.partition(":")
        if not pattern:
            raise ValueError(f"SIGNAL {item!r}: expected MESSAGE.SIGNAL or SIGNAL")
        groups[-1].append((pattern, fmt))
    groups = [g for g in groups if g]
    if not groups:
        raise ValueError("SIGNAL: expected at least one signal, e.g. IMU_Z.AccelZ")
    return groups


def match_series(db: Any, groups: list[list[tuple[str, str]]]) -> list[list[Series]]:
    """The DBC signals each pattern names, per subplot (ValueError for a pattern naming none)."""
    names = [(m, s) for m in db.messages for s in m.signals]
    out: list[list[Series]] = []
    for group in groups:
        series: list[Series] = []
        for pattern, fmt in group:
            full = pattern if "." in pattern else f"*.{pattern}"
            hits = [(m, s) for m, s in names if fnmatch.fnmatchcase(f"{m.name}.{s.name}", full)
                    and (s.name not in E2E_SIGNALS or not _WILD.search(pattern))]
            if not hits:
                example = f"{names[0][0].name}.{names[0][1].name}" if names else "MSG.SIG"
                raise ValueError(f"SIGNAL {pattern!r}: matches no signal of the DBC: expected "
                                 f"MESSAGE.SIGNAL such as {example} (wildcards allowed)")
            for m, s in hits:
                choices = {int(k): str(v) for k, v in (s.choices or {}).items()}
                series.append(Series(m.name, s.name, s.unit or "", choices, fmt))
        out.append(series)
    return out


def _decoders(dbc: str, db: Any) -> list[Callable[[Any], tuple[str | None, dict[str, float],
                                                              bool]]]:
    """Frame decoders tried in order: the bench codec's two profiles (E2E checked) when the DBC
    is a bench DBC, then plain cantools. Each returns ``(name, signals, known)``."""
    out: list[Callable[[Any], tuple[str | None, dict[str, float], bool]]] = []
    for fd in (False, True):
        try:
            codec = Codec(Path(dbc), fd=fd)
        except ValueError:  # not a bench DBC (no E2E signals): cantools alone
            break

        def bench(msg: Any, codec: Codec = codec) -> tuple[str | None, dict[str, float], bool]:
            d = codec.decode(msg)
            return d.name, d.signals, d.name is not None

        out.append(bench)

    def plain(msg: Any) -> tuple[str | None, dict[str, float], bool]:
        if msg.is_error_frame or msg.is_remote_frame:
            return None, {}, False
        try:
            message = db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            return None, {}, False
        try:
            values = message.decode(bytes(msg.data), decode_choices=False)
        except Exception:  # cantools raises several types on a bad length or multiplexer
            return message.name, {}, True
        return message.name, {k: float(v) for k, v in values.items()}, True

    out.append(plain)
    return out


def collect(log: str, dbc: str, groups: list[list[tuple[str, str]]],
            start: float | None = None, stop: float | None = None,
            report: LogReadReport | None = None) -> PlotData:
    """Read ``log`` and fill the series the patterns name (see the module docstring)."""
    db = load_dbc(dbc)
    data = PlotData(match_series(db, groups))
    wanted: dict[str, list[Series]] = {}
    for series in data.subplots:
        for s in series:
            wanted.setdefault(s.message, []).append(s)
    decoders = _decoders(dbc, db)
    for msg in iter_frames(log, tolerant=report is not None, report=report):
        data.frames += 1
        if data.start_time is None:
            data.start_time = msg.timestamp
        t = msg.timestamp - data.start_time
        if (start is not None and t < start) or (stop is not None and t > stop):
            continue
        for decode in decoders:
            name, signals, known = decode(msg)
            if known:
                break
        if name not in wanted:
            continue
        if not signals:
            data.rejected += 1
            continue
        for s in wanted[name]:
            if s.signal in signals:
                s.t.append(t)
                s.y.append(signals[s.signal])
    return data


def _interactive_backend() -> bool:
    import matplotlib

    try:
        from matplotlib.backends import BackendFilter, backend_registry

        interactive = backend_registry.list_builtin(BackendFilter.INTERACTIVE)
    except ImportError:  # matplotlib < 3.9
        interactive = list(getattr(matplotlib.rcsetup, "interactive_bk", []))
    return matplotlib.get_backend().lower() in {b.lower() for b in interactive}


def figure(data: PlotData, title: str) -> Any:
    """The matplotlib figure: one subplot per group on a shared time axis. In a subplot the
    first unit is on the left y axis, signals of other units on a right one (``twinx``); each
    axis is labelled with its unit; choice signals are drawn as steps with their names as
    ticks."""
    import matplotlib.pyplot as plt

    n = len(data.subplots)
    fig, axes = plt.subplots(n, 1, figsize=(10, 2.2 + 2.3 * n), sharex=True, squeeze=False)
    for ax, series in zip(axes[:, 0], data.subplots, strict=True):
        drawn = [s for s in series if s.t] or series
        units = list(dict.fromkeys(s.unit for s in drawn))
        right = ax.twinx() if len(units) > 1 else None
        lines = []
        for k, s in enumerate(drawn):
            target = ax if right is None or s.unit == units[0] else right
            style = {"color": f"C{k % 10}", "label": s.label + (f" ({s.unit})" if s.unit else "")}
            if s.fmt:
                lines += target.plot(s.t, s.y, s.fmt, **style)
            elif s.choices:
                lines += target.step(s.t, s.y, where="post", lw=1.0, **style)
            else:
                lines += target.plot(s.t, s.y, lw=0.8, **style)
        for target, group in ((ax, [s for s in drawn if right is None or s.unit == units[0]]),
                              (right, [s for s in drawn if right is not None
                                       and s.unit != units[0]])):
            if target is None or not group:
                continue
            choices: dict[int, str] = {}
            for s in group:
                choices.update(s.choices)
            if choices and all(s.choices for s in group):
                target.set_yticks(sorted(choices), [choices[k] for k in sorted(choices)])
            if len(group) == 1:
                target.set_ylabel(group[0].label + (f" ({group[0].unit})"
                                                    if group[0].unit else ""))
            else:
                target.set_ylabel(", ".join(dict.fromkeys(s.unit for s in group)))
        ax.grid(True, alpha=0.3)
        if len(drawn) > 1:
            ax.legend(lines, [ln.get_label() for ln in lines], fontsize=8, loc="upper right",
                      ncol=min(3, len(drawn)))
    axes[-1, 0].set_xlabel("t (s) from the first frame")
    if data.start_time is not None and data.start_time > 1e8:  # an absolute (epoch) time
        import datetime

        start = datetime.datetime.fromtimestamp(data.start_time, datetime.UTC)
        title += f", first frame {start:%Y-%m-%d %H:%M:%S} UTC"
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def run(args: argparse.Namespace) -> int:
    groups = parse_signals(args.signals)
    log_format(args.log)
    input_file(args.log, "log")
    out = output_file(args.output, "-o/--output") if args.output else None
    if out is not None and out.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise BenchError(f"-o {str(out)!r}: expected a .png, .svg or .pdf file name")
    if out is None and not _interactive_backend():
        raise BenchError("no display for a plot window here: give -o FILE.png")
    rep = LogReadReport(args.log, Path(args.log).suffix.lower())
    data = collect(args.log, args.dbc, groups, args.start, args.stop, rep)
    empty = [s.label for series in data.subplots for s in series if not s.t]
    if len(empty) == sum(len(g) for g in data.subplots):
        raise BenchError(f"{args.log}: none of its {data.frames} frames carries "
                         f"{', '.join(empty[:6])}{' ...' if len(empty) > 6 else ''}")
    for label in empty:
        print(f"bench plot: note: no valid frame of {label} in {args.log}", file=sys.stderr)
    if data.rejected:
        print(f"bench plot: note: {data.rejected} frames left out (E2E CRC or length wrong)",
              file=sys.stderr)
    if not rep.complete:
        print(f"bench plot: note: {args.log} is damaged: plotted the {rep.frames} frames before "
              f"{rep.unit} {rep.stopped_at} ({rep.error})", file=sys.stderr)
    fig = figure(data, args.title or Path(args.log).name)
    import matplotlib.pyplot as plt

    if out is not None:
        fig.savefig(out, dpi=100)
        plt.close(fig)
        points = sum(len(s.t) for series in data.subplots for s in series)
        print(f"{out}: {points} points of {sum(len(g) for g in data.subplots) - len(empty)} "
              f"signals from {data.frames} frames")
    else:
        plt.show()
    return 0
