"""The bus options of every bench command that opens a bus, python-can's ``can.logger`` set.

:func:`add_bus_arguments` adds them to a parser; :func:`bus_from_args` opens the bus they name
(through :func:`bridge.bus.open_bus`, so python-can's environment and config file fill what is
not given); :func:`resolved_config` says what that would be without opening it. The
``NAME=VALUE`` items of ``--timing`` and ``--bus-kwargs`` are checked when the bus opens, so a
bad one is a one-line :class:`bridge.errors.BusOpenError`, not an argparse usage dump.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

import can

from bridge.bus import UDP_PORT, configured_interface, given_config, open_bus
from bridge.errors import BusOpenError


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add python-can's bus options (``can.logger``'s names) to ``parser``.

    ``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, ``--fd``, ``--data-bitrate``,
    ``--timing``, ``--bus-kwargs`` and (udp_multicast) ``--port``. Anything not given comes from
    python-can's environment variables and config file (:func:`open_bus`). ``--timing`` and
    ``--bus-kwargs`` items are checked when the bus opens (:func:`bus_kwargs_from_args`), so a
    bad one is a one-line :class:`BusOpenError`, not an argparse usage dump.
    """
    group = parser.add_argument_group(
        "CAN bus (python-can; default vcan0, else udp_multicast; CAN_INTERFACE, CAN_CHANNEL, "
        "CAN_BITRATE, CAN_CONFIG and can.conf fill what is not given)")
    group.add_argument(
        "-i", "--interface", help="python-can interface, e.g. socketcan, udp_multicast, pcan"
    )
    group.add_argument("-c", "--channel", help="channel, e.g. vcan0, can0 or a multicast group")
    group.add_argument("-b", "--bitrate", type=int, help="nominal bitrate in bit/s")
    group.add_argument("--fd", action="store_true", help="CAN FD (the 64-byte frame profile)")
    group.add_argument("--data-bitrate", type=int, default=None, metavar="BIT/S",
                       help="CAN FD data-phase bitrate in bit/s")
    group.add_argument("--timing", nargs="+", default=None, metavar="NAME=INT",
                       help="bit timing, as python-can's can.BitTiming (f_clock brp tseg1 tseg2 "
                       "sjw [nof_samples]) or can.BitTimingFd (f_clock nom_brp nom_tseg1 "
                       "nom_tseg2 nom_sjw data_brp data_tseg1 data_tseg2 data_sjw)")
    group.add_argument("--port", type=int, default=None,
                       help=f"udp_multicast port (default {UDP_PORT})")
    group.add_argument("--bus-kwargs", nargs="+", default=None, metavar="NAME=VALUE",
                       help="more keyword arguments for can.Bus, as python-can's can.logger: "
                       "-i vector -c 1 --bus-kwargs app_name=MyCanApp serial=1234")


_NAME_VALUE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=(\S*)")
_TIMING_KEYS = ("f_clock", "brp", "tseg1", "tseg2", "sjw", "nof_samples")
_TIMING_FD_KEYS = ("f_clock", "nom_brp", "nom_tseg1", "nom_tseg2", "nom_sjw", "data_brp",
                   "data_tseg1", "data_tseg2", "data_sjw")


def _name_values(items: list[str] | None, option: str) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or ():
        m = _NAME_VALUE.fullmatch(item)
        if m is None:
            raise ValueError(f"{option} {item!r}: expected NAME=VALUE, e.g. "
                             + ("f_clock=8000000" if option == "--timing" else "serial=1234"))
        out[m.group(1)] = m.group(2)
    return out


def parse_timing(items: list[str] | None) -> can.BitTiming | can.BitTimingFd | None:
    """``--timing`` items as a python-can bit timing (None when not given).

    Raises
    ------
    ValueError
        An item that is not ``NAME=INT``, a missing or unknown field, or a timing python-can
        rejects (the message names ``--timing``).
    """
    raw = _name_values(items, "--timing")
    if not raw:
        return None
    fd = any(k.startswith(("nom_", "data_")) for k in raw)
    keys = _TIMING_FD_KEYS if fd else _TIMING_KEYS
    unknown = sorted(set(raw) - set(keys))
    missing = [k for k in keys if k not in raw and k != "nof_samples"]
    if unknown or missing:
        what = f"unknown {unknown}" if unknown else f"missing {missing}"
        raise ValueError(f"--timing: {what}: expected {' '.join(keys)}")
    try:
        values = {k: int(v, 0) for k, v in raw.items()}
        if fd:
            return can.BitTimingFd(**values, strict=False)
        return can.BitTiming(**values, strict=False)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"--timing {' '.join(items or ())}: {exc}") from None


def bus_kwargs_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments for :func:`open_bus` beyond interface/channel/bitrate/fd.

    ``--bus-kwargs`` values are cast as python-can casts them (``can.util.cast_from_string``:
    ints, floats, booleans, else strings); ``--data-bitrate``, ``--timing``, ``--port`` are added
    when given.

    Raises
    ------
    ValueError
        A malformed item, or ``--port`` on another interface than udp_multicast.
    """
    out: dict[str, Any] = {k: can.util.cast_from_string(v) for k, v in
                           _name_values(getattr(args, "bus_kwargs", None), "--bus-kwargs").items()}
    data_bitrate = getattr(args, "data_bitrate", None)
    if data_bitrate is not None:
        out["data_bitrate"] = data_bitrate
    timing = parse_timing(getattr(args, "timing", None))
    if timing is not None:
        out["timing"] = timing
    port = getattr(args, "port", None)
    if port is not None:
        iface = getattr(args, "interface", None) or configured_interface()
        if iface not in (None, "udp_multicast"):
            raise ValueError(f"--port {port}: only for -i udp_multicast (this bus is {iface})")
        if not 0 < port < 65536:
            raise ValueError(f"--port {port}: expected 1 .. 65535")
        out["port"] = port
    return out


def bus_from_args(args: argparse.Namespace, **kwargs: Any) -> can.BusABC:
    """Open the bus named by :func:`add_bus_arguments` options (``kwargs`` win over them).

    Raises
    ------
    BusOpenError
        One line, also for a malformed ``--timing``/``--bus-kwargs``/``--port``.
    """
    iface, channel = getattr(args, "interface", None), getattr(args, "channel", None)
    try:
        extra = {**bus_kwargs_from_args(args), **kwargs}
    except ValueError as exc:
        raise BusOpenError(iface, channel, str(exc), "correct that option (--help lists the "
                           "bus options and their forms)") from None
    return open_bus(iface, channel, getattr(args, "bitrate", None),
                    fd=bool(getattr(args, "fd", False)), **extra)


def resolved_config(args: argparse.Namespace) -> dict[str, Any]:
    """The bus configuration :func:`bus_from_args` would open, without opening it.

    python-can's ``load_config`` merge of the options, the environment and the config file,
    with the bench's defaults; ``{}`` when the configuration is unusable (opening will say why).
    """
    try:
        given = given_config(getattr(args, "interface", None), getattr(args, "channel", None),
                       getattr(args, "bitrate", None), bus_kwargs_from_args(args))
        return dict(can.util.load_config(config=given))
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError):
        return {}
