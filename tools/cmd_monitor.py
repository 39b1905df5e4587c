"""``bench monitor``: a live table of the bus, one row per DBC message.

Rows show the receive rate against the DBC cycle time, the last decoded values, E2E errors
(CRC, counter jumps/repeats, frames lost), timeouts, and the bus load at the configured bitrate
(see :mod:`bridge.busload`). :class:`MonitorState` builds everything from frames without a bus,
so it is tested directly; :func:`run` only feeds it from the bus and redraws.

Timeouts and rates are judged at the time up to which every frame has been read: the moment the
receive queue was last found empty, or, while the monitor is behind (a loaded host, a redraw),
the receive timestamp of the newest frame read. Judged on the wall clock instead, a monitor a few
milliseconds behind a 500 Hz bus flags every message as timed out.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections import deque
from typing import Any

import can
from rich.console import Console
from rich.live import Live
from rich.table import Table

from bridge.bus_args import add_bus_arguments, bus_from_args, resolved_config
from bridge.busload import DEFAULT_BITRATE, DEFAULT_DATA_BITRATE, BusLoadMeter
from bridge.codec import Codec
from bridge.errors import BridgeError
from tools.checks import bus_reaches_peers
from tools.errors import BenchError
from tools.nodemcap import add_foxglove_argument, monitor_live
from tools.runfiles import bus_description, enlarge_receive_buffer

HIDDEN_SIGNALS = ("CRC", "Counter")


class MonitorState:
    """What the monitor knows: per-message arrival times and the codec's statistics.

    Parameters
    ----------
    codec : Codec
        Decodes and counts (a passive codec: ``node=None``).
    bitrate, data_bitrate : float
        For the bus load (bit/s).
    window_s : float
        Window for rates and load (s).
    """

    def __init__(
        self,
        codec: Codec,
        bitrate: float = DEFAULT_BITRATE,
        data_bitrate: float = DEFAULT_DATA_BITRATE,
        window_s: float = 1.0,
    ) -> None:
        self.codec = codec
        self.window_s = window_s
        self.meter = BusLoadMeter(bitrate, data_bitrate, window_s)
        self.arrivals: dict[str, deque[float]] = {n: deque() for n in codec.message_names()}
        self.frames = 0
        self.newest = -math.inf  # receive time of the newest frame fed (s)
        self.drained_at = -math.inf  # when the receive queue was last found empty (s)
        self.formats = {name: _signal_formats(codec, name) for name in codec.message_names()}

    def feed(self, msg: can.Message) -> None:
        """Account for one received frame."""
        self.frames += 1
        self.newest = max(self.newest, msg.timestamp)
        self.meter.add(msg)
        decoded = self.codec.decode(msg)
        if decoded.name is not None:
            self.arrivals[decoded.name].append(msg.timestamp)

    def drained(self, now: float) -> None:
        """The receive queue was found empty at ``now`` (s): every frame before it is fed."""
        self.drained_at = now

    def judge_time(self) -> float:
        """The time (s) up to which every frame has been fed (see the module docstring)."""
        t = max(self.newest, self.drained_at)
        return t if math.isfinite(t) else time.time()

    def behind_s(self, wall: float) -> float:
        """How far (s) the frames fed lag ``wall`` while the queue is not empty (else 0)."""
        if self.drained_at >= self.newest or not math.isfinite(self.newest):
            return 0.0
        return max(0.0, wall - self.newest)

    def rate_hz(self, name: str, now: float) -> float:
        """Frames of ``name`` per second over the last window."""
        q = self.arrivals[name]
        while q and q[0] <= now - self.window_s:
            q.popleft()
        return len(q) / self.window_s

    def rows(self, now: float) -> list[dict[str, Any]]:
        """One dict per message: name, id, rate, expected rate, values, errors, timeout flag."""
        late = set(self.codec.timeouts(now))
        out = []
        for name in self.codec.message_names():
            st = self.codec.stats.messages[name]
            cycle = self.codec.cycle_time_s(name)
            fmt = self.formats[name]
            values = {k: fmt[k](v) if k in fmt else v for k, v in st.last_signals.items()
                      if k not in HIDDEN_SIGNALS}
            out.append(
                {
                    "name": name,
                    "id": self.codec.frame_id(name),
                    "rate_hz": self.rate_hz(name, now),
                    "expected_hz": 1.0 / cycle if cycle else None,
                    "frames": st.frames,
                    "values": values,
                    "crc_errors": st.crc_error,
                    "counter_errors": st.counter_jump + st.repeated,
                    "lost": st.lost,
                    "other_errors": st.wrong_length + st.decode_error,
                    "timed_out": name in late,
                    "timeouts": st.timeouts,
                }
            )
        return out

    def load(self, now: float) -> float:
        """Bus load (fraction) over the last window."""
        return self.meter.load(now)


def _signal_formats(codec: Codec, name: str) -> dict[str, Any]:
    """Per signal of ``name`` with DBC choices: a function giving the choice name of a decoded
    number (``Mode=active``, as ``cantools monitor`` shows it)."""
    out: dict[str, Any] = {}
    for sig in codec.spec(name).message.signals:
        if sig.choices:
            choices = {int(k): str(v) for k, v in sig.choices.items()}

            def choice(v: Any, choices: dict[int, str] = choices) -> Any:
                return choices.get(int(v), v)

            out[sig.name] = choice
    return out


def _fmt_values(values: dict[str, Any], limit: int = 6) -> str:
    parts = [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items()]
    more = len(parts) - limit
    return " ".join(parts[:limit]) + (f" (+{more})" if more > 0 else "")


def build_table(state: MonitorState, now: float, behind_s: float = 0.0) -> Table:
    """The rich table for ``state`` judged at ``now`` (s, the clock of ``msg.timestamp``).

    Message names and numbers never wrap or shorten; the values column wraps between signals.
    ``behind_s`` > 0.1 is shown in the title (the monitor is reading frames that old).
    """
    load = state.load(now)
    unknown = sum(state.codec.stats.unknown_ids.values())
    title = (
        f"bus load {100 * load:.1f}% at {state.meter.bitrate / 1e3:g} kbit/s"
        + (f" / {state.meter.data_bitrate / 1e6:g} Mbit/s" if state.codec.fd else "")
        + f"  frames {state.frames}  unknown ids {unknown}"
        + (f"  [bold yellow]behind {behind_s:.1f} s[/]" if behind_s > 0.1 else "")
    )
    # one space between columns, none at the edges: 80 columns leave ~20 for the values
    table = Table(title=title, expand=False, padding=(0, 1), collapse_padding=True,
                  pad_edge=False, caption="CRC: CRC errors, cnt: counter jumps and repeats, "
                  "lost: frames lost, t/o: timeouts (NOW: late now)")
    width = max((len(n) for n in state.codec.message_names()), default=7)
    table.add_column("message", no_wrap=True, min_width=width)
    for col in ("id", "Hz", "DBC"):
        table.add_column(col, justify="right", no_wrap=True)
    table.add_column("last values", overflow="fold", ratio=1, min_width=12)
    for col in ("CRC", "cnt", "lost", "t/o"):
        table.add_column(col, justify="right", no_wrap=True)
    for row in state.rows(now):
        timeout = ("[bold red]NOW[/] " if row["timed_out"] else "") + str(row["timeouts"])
        table.add_row(
            row["name"],
            f"0x{row['id']:03X}",
            f"{row['rate_hz']:.0f}",
            f"{row['expected_hz']:.0f}" if row["expected_hz"] else "event",
            _fmt_values(row["values"]) if row["frames"] else "[dim]never seen[/]",
            str(row["crc_errors"]),
            str(row["counter_errors"]),
            str(row["lost"]),
            timeout,
        )
    return table


def add_subparser(subparsers: Any) -> None:
    p = subparsers.add_parser("monitor", help="live table of the bench's CAN traffic")
    add_bus_arguments(p)
    add_foxglove_argument(p, "the frames heard, decoded through the DBC,")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--once", action="store_true",
                   help="listen (1 s or --duration, or until Ctrl-C), print once")
    p.add_argument("--dbc", default=None, help="DBC file (default dbc/suspension.dbc)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace, console: Console | None = None) -> int:
    """Monitor until Ctrl-C or ``--duration``; returns 0."""
    duration = args.duration
    if duration is not None and not duration > 0:
        raise ValueError(f"--duration {duration}: expected seconds > 0")
    if args.once and duration is None:
        duration = 1.0
    codec = Codec(args.dbc, fd=args.fd)
    config = resolved_config(args)  # -b / --data-bitrate, else python-can's config, for the load
    state = MonitorState(
        codec,
        bitrate=config.get("bitrate") or DEFAULT_BITRATE,
        data_bitrate=config.get("data_bitrate") or DEFAULT_DATA_BITRATE,
    )
    bus_reaches_peers(args)
    console = console or Console()
    tap = monitor_live(args)  # --foxglove: the frames served live too
    try:
        bus = bus_from_args(args)
    except BridgeError as exc:
        raise BenchError(str(exc)) from None
    enlarge_receive_buffer(bus)  # frames queue while the table redraws
    start = time.monotonic()
    codec.start(time.time())
    # on stderr, so scripts (and tests) know when frames start being counted
    print(f"bench monitor: listening on {bus_description(bus)}", file=sys.stderr, flush=True)
    try:
        if args.once:
            with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C ends the listening early
                _listen(bus, state, start, duration, None, tap)
            _drain(bus, state)  # what arrived before the stop is counted too
            console.print(_table(state))
        else:
            with Live(_table(state), console=console, refresh_per_second=4) as live:
                _listen(bus, state, start, duration, live, tap)
    except KeyboardInterrupt:
        console.print("[dim]monitor: interrupted[/]")
    finally:
        bus.shutdown()
        if tap is not None:
            tap.close()
    return 0


def _table(state: MonitorState) -> Table:
    return build_table(state, state.judge_time(), state.behind_s(time.time()))


def _drain(bus: can.BusABC, state: MonitorState, budget_s: float = 5.0) -> None:
    """Feed ``state`` the frames already queued (for at most ``budget_s`` seconds)."""
    end = time.monotonic() + budget_s
    while time.monotonic() < end:
        msg = bus.recv(0.0)
        if msg is None:
            state.drained(time.time())
            return
        state.feed(msg)


def _listen(
    bus: can.BusABC, state: MonitorState, start: float, duration: float | None, live: Live | None,
    tap: Any = None,
) -> None:
    """Feed ``state`` until ``duration`` (s) has passed; redraw ``live`` 4 times a second.

    Between redraws the queue is read until empty (then :meth:`MonitorState.drained` marks the
    moment) or until the next redraw is due.
    """
    next_draw = 0.0
    while duration is None or time.monotonic() - start < duration:
        msg = bus.recv(0.05)
        while msg is not None:
            state.feed(msg)
            if tap is not None:
                tap.feed(msg)
            if live is not None and time.monotonic() >= next_draw:
                break
            msg = bus.recv(0.0)
        if msg is None:
            state.drained(time.time())
        now = time.monotonic()
        if live is not None and now >= next_draw:
            live.update(_table(state))
            next_draw = now + 0.25
