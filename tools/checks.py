"""Checks of command-line values made before a command does any work or opens a bus.

Each raises :class:`tools.errors.BenchError` (or ``FileNotFoundError`` / ``IsADirectoryError``)
with one line naming the option, the value and what was expected, so ``tools.cli`` prints it
with exit code 2. Output paths are checked up front so that a long run never ends with an
unwritable file, and nothing existing is touched by a command that fails.
"""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path
from typing import Any

from tools.errors import BenchError


def number(value: float | None, what: str, *, lo: float | None = None,
           hi: float | None = None, lo_open: bool = True, unit: str = "") -> float:
    """``value`` as a finite float in ``(lo, hi]`` (``[lo, hi]`` with ``lo_open=False``).

    Raises
    ------
    BenchError
        ``"<what> <value>: expected ..."``.
    """
    u = f" {unit}" if unit else ""
    lo_txt = "" if lo is None else (f"> {lo:g}" if lo_open else f">= {lo:g}")
    hi_txt = "" if hi is None else f"<= {hi:g}"
    want = " and ".join(t for t in (lo_txt, hi_txt) if t) or "a number"
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise BenchError(f"{what} {value!r}: expected a finite number {want}{u}") from None
    if not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) or (
            hi is not None and v > hi):
        raise BenchError(f"{what} {value!r}: expected a finite number {want}{u}")
    return v


#: Room kept in an output file's name for the temporary file written beside it (``.part``...).
TEMP_NAME_ROOM = 16


def path_names(path: str | Path, what: str, *, spare: int = 0) -> Path:
    """``path`` if the file system can hold its names: each component at most ``NAME_MAX``
    (255 on Linux file systems) less ``spare`` characters, the whole at most ``PATH_MAX``.

    Raises
    ------
    BenchError
        ``"<what> '<path>': a name of N characters is too long: expected at most 255 ..."``.
    """
    p = Path(path)
    name_max, path_max = 255, 4096
    with contextlib.suppress(OSError, ValueError):
        name_max = os.pathconf(_existing_ancestor(p), "PC_NAME_MAX")
        path_max = os.pathconf(_existing_ancestor(p), "PC_PATH_MAX")
    shown = str(p) if len(str(p)) <= 80 else str(p)[:60] + "..." + str(p)[-16:]
    parts = p.parts
    for i, part in enumerate(parts):
        limit = name_max - (spare if i == len(parts) - 1 else 0)
        if len(os.fsencode(part)) > limit:
            room = (f" (the file system's {name_max} less {spare} for a temporary name)"
                    if limit < name_max else " (the file system's limit)")
            raise BenchError(f"{what} {shown!r}: a name of {len(os.fsencode(part))} characters is "
                             f"too long: expected at most {limit}{room}")
    if len(os.fsencode(str(p))) >= path_max:
        raise BenchError(f"{what} {shown!r}: a path of {len(os.fsencode(str(p)))} characters is "
                         f"too long: expected fewer than {path_max}")
    return p


def _existing_ancestor(p: Path) -> Path:
    """The nearest folder of ``p`` (or ``p``) that exists, without statting long names."""
    q = p.absolute()
    while True:
        try:
            if q.exists():
                return q
        except OSError:
            pass
        if q.parent == q:
            return q
        q = q.parent


def input_file(path: str | Path, what: str) -> Path:
    """An existing regular file (``what`` names it: ``"log"``, ``"--model"``...)."""
    p = path_names(path, what)
    if p.is_dir():
        raise IsADirectoryError(f"{what} {str(p)!r}: is a directory: expected a file")
    if not p.is_file():
        raise FileNotFoundError(f"{what} {str(p)!r}: no such file")
    return p


def output_file(path: str | Path | None, what: str) -> Path | None:
    """A path a file can be written to (``None`` and ``"-"`` pass as they are).

    Raises
    ------
    BenchError
        When it is a directory, or its folder does not exist or is not writable.
    """
    if path is None or str(path) == "-":
        return None
    p = path_names(path, what, spare=TEMP_NAME_ROOM)
    if p.is_dir():
        raise BenchError(f"{what} {str(p)!r}: is a directory: expected a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise BenchError(f"{what} {str(p)!r}: folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise BenchError(f"{what} {str(p)!r}: not writable")
    return p


def output_dir(path: str | Path | None, what: str) -> Path | None:
    """A folder that exists or can be made (``None`` passes)."""
    if path is None:
        return None
    p = path_names(path, what)
    if p.exists() and not p.is_dir():
        raise BenchError(f"{what} {str(p)!r}: is a file: expected a folder")
    ancestor = p
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir() or not os.access(ancestor, os.W_OK):
        raise BenchError(f"{what} {str(p)!r}: cannot create it under {str(ancestor)!r}")
    return p


def node_options(args: object) -> None:
    """Check the options of ``bench sim``/``control``/``run`` that exist on ``args``.

    Called before the bus opens, so that a bad value never leaves a bus or a log half open and
    a long run never ends on an unwritable output.
    """
    opts: dict[str, Any] = vars(args)
    get = opts.get
    for name, unit in (("duration", "s"), ("force_limit", "N"), ("force_rate_limit", "N/s"),
                       ("force_ramp", "s"), ("lockstep_timeout", "s"),
                       ("plant_timeout", "s"), ("plant_start_timeout", "s"),
                       ("start_timeout", "s")):
        if get(name) is not None:
            number(get(name), "--" + name.replace("_", "-"), lo=0.0, unit=unit)
    parse_options(get("controller_option"))
    periods, shift, model = get("campaign_periods"), get("cg_shift"), get("model")
    if periods is not None and periods < 2:
        raise BenchError(f"--campaign-periods {periods}: expected >= 2")
    if periods is not None:  # the campaign's tables must fit in memory
        from controller.campaign_memory import check_campaign_memory

        rate = get("rate")
        try:
            check_campaign_memory(float(rate if rate is not None else 500.0), periods,
                                  "--campaign-periods")
        except ValueError as exc:
            raise BenchError(str(exc)) from None
    if shift is not None and not (math.isfinite(shift) and -1.0 < shift < 1.0):
        raise BenchError(f"--cg-shift {shift!r}: expected a fraction in (-1, 1)")
    if "vehicle" in opts:
        from sim.vehicle import resolve_vehicle

        resolve_vehicle(get("vehicle"))
    if model is not None:
        from controller.model_file import load_model_file

        try:  # read whole and checked: shapes, finite values, a stable loop
            load_model_file(input_file(model, "--model"))
        except ValueError as exc:
            raise BenchError(f"--model: {exc}") from None
    for name in ("mcap", "stats", "save_model", "json"):
        output_file(get(name), "--" + name.replace("_", "-"))
    if get("foxglove") is not None:
        from tools.nodemcap import foxglove_node_args, foxglove_port

        foxglove_port(args)  # type: ignore[arg-type]
        if get("command") == "run":
            foxglove_node_args(args)  # type: ignore[arg-type]
    if get("command") == "run":
        output_dir(get("out"), "--out")


def bus_reaches_peers(args: object) -> None:
    """Refuse python-can's ``virtual`` bus where nobody could be at the other end.

    The virtual bus carries frames only between buses of one process. ``bench run``'s plant
    and controller are two processes, so it can never work there; a node, monitor or replay
    started as the ``bench`` program (``standalone`` set by :func:`tools.cli.entry`) is alone in
    its process. Called from Python (``tools.cli.main``), the caller may hold the other end.
    The interface may come from ``-i``, ``CAN_INTERFACE`` or python-can's config file.

    Raises
    ------
    BenchError
        One line with the reason and what to use instead.
    """
    from bridge.bus import configured_interface

    opts: dict[str, Any] = vars(args)
    command = opts.get("command")
    if command != "run" and not opts.get("standalone"):
        return
    given = opts.get("interface")
    iface = given or configured_interface()
    if iface != "virtual":
        return
    source = "-i virtual" if given else "interface virtual (python-can config/CAN_INTERFACE)"
    who = ("bench run's plant and controller are two processes" if command == "run"
           else f"bench {command} is alone in its process")
    raise BenchError(f"{source}: python-can's virtual bus does not cross processes and {who}: "
                     "use -i socketcan -c vcan0, or -i udp_multicast (the default without vcan0)")


def add_option_argument(p: Any) -> None:
    """``--controller-option KEY=VALUE`` (repeatable): :attr:`ControllerSetup.options`."""
    p.add_argument("--controller-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting for the controller (ControllerSetup.options; repeatable)")


def parse_options(values: list[str] | None) -> dict[str, str]:
    """``["k=v", ...]`` of ``--controller-option`` as a dict (:class:`BenchError` on a value
    without ``=`` or with an empty key)."""
    out: dict[str, str] = {}
    for item in values or []:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise BenchError(f"--controller-option {item!r}: expected KEY=VALUE")
        out[key.strip()] = value
    return out
