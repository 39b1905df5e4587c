"""The node's log: ``--mcap FILE``, the live view ``--foxglove [PORT]``, the files attached.

:func:`node_logger` opens the node's :class:`bridge.mcap_proc.ProcessLog` (written by a child
process, off the node's loop and GIL) and attaches the DBC the node speaks (``suspension.dbc``,
``text/x-dbc``) and the run configuration (``config.json``, ``application/json``: the command,
its arguments and every option's value), so a file says how it was made. With ``--foxglove``
the writer process also serves every topic over the Foxglove WebSocket protocol on
``127.0.0.1:PORT`` (:mod:`bridge.foxglove_live`); without ``--mcap`` the records are then
served only (the file is ``/dev/null``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from bridge.dbc import DEFAULT_DBC
from bridge.foxglove_live import DEFAULT_PORT, check_port
from bridge.mcap_proc import ProcessLog
from tools.errors import BenchError


def add_foxglove_argument(p: argparse.ArgumentParser, what: str = "the node's topics") -> None:
    """``--foxglove [PORT]`` (default port 8765)."""
    p.add_argument("--foxglove", nargs="?", type=int, const=DEFAULT_PORT, default=None,
                   metavar="PORT",
                   help=f"serve {what} live over the Foxglove WebSocket protocol on "
                   f"127.0.0.1:PORT (default {DEFAULT_PORT}; needs the foxglove-sdk package)")


def foxglove_port(args: argparse.Namespace) -> int | None:
    """The checked ``--foxglove`` port, or None; refuses it without the foxglove-sdk package."""
    port = getattr(args, "foxglove", None)
    if port is None:
        return None
    try:
        check_port(port)
    except ValueError as exc:
        raise BenchError(str(exc)) from None
    if importlib.util.find_spec("foxglove") is None:
        raise BenchError("--foxglove: the foxglove-sdk package is not installed (pip install "
                         "'suspension-bench[foxglove]')")
    return int(port)


def _jsonable(value: Any) -> Any:
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return str(value)


def run_config(args: argparse.Namespace, node: str) -> dict[str, Any]:
    """The ``config.json`` attachment: command line, every option, versions."""
    try:
        version = metadata.version("suspension-bench")
    except metadata.PackageNotFoundError:
        version = "unknown"
    options = {k: _jsonable(v) for k, v in sorted(vars(args).items()) if k != "func"}
    return {"node": node, "argv": [Path(sys.argv[0]).name, *sys.argv[1:]], "options": options,
            "suspension_bench": version, "python": sys.version.split()[0]}


def attach_run_files(log: Any, args: argparse.Namespace, node: str) -> None:
    """Attach the DBC and the run configuration to ``log``."""
    dbc = Path(getattr(args, "dbc", None) or DEFAULT_DBC)
    log.attach(dbc.name, dbc.read_bytes(), "text/x-dbc")
    log.attach("config.json", json.dumps(run_config(args, node), indent=1).encode(),
               "application/json")


def node_logger(args: argparse.Namespace, node: str = "") -> ProcessLog | None:
    """The node's log for ``--mcap`` / ``--foxglove`` (decoded topics unless
    ``--no-mcap-decoded``), with the DBC and run configuration attached; None with neither
    option. The node's loop pumps it (``pump="caller"``): no thread takes the node's GIL."""
    port = foxglove_port(args)
    if not args.mcap and port is None:
        return None
    log = ProcessLog(args.mcap or os.devnull, decoded=getattr(args, "mcap_decoded", True),
                     node=node, foxglove_port=port, pump="caller")
    attach_run_files(log, args, node)
    return log


def foxglove_node_args(args: argparse.Namespace) -> dict[str, list[str]]:
    """``bench run --foxglove PORT``: the plant serves on PORT, the controller on PORT + 1
    (0: each any free port, printed in its log)."""
    port = foxglove_port(args)
    if port is None:
        return {}
    if port == 65535:
        raise BenchError("--foxglove 65535: expected at most 65534 (the controller serves on "
                         "PORT + 1)")
    return {"plant": ["--foxglove", str(port)],
            "controller": ["--foxglove", str(port + 1 if port else 0)]}


class LiveMonitor:
    """``bench monitor --foxglove``: the frames heard served live (``/can/frames`` and the
    decoded ``/can/decoded/<Message>`` topics), nothing written; :meth:`feed` each frame."""

    def __init__(self, port: int, dbc: str | Path | None = None) -> None:
        from bridge.dbc import load_database
        from bridge.foxglove_live import LiveServer
        from bridge.mcap_log import McapLogger

        try:
            self.server = LiveServer(port, name="bench monitor", keep_file=False)
        except RuntimeError as exc:
            raise BenchError(f"--foxglove {port}: cannot serve ({exc})") from None
        self.log = McapLogger(os.devnull, db=load_database(dbc), node="monitor",
                              live=self.server, flush_interval=None)
        print(f"bench monitor: Foxglove live view on ws://127.0.0.1:{self.server.port}",
              file=sys.stderr, flush=True)

    def feed(self, msg: Any) -> None:
        self.log.on_message_received(msg)

    def close(self) -> None:
        self.log.close()
        self.server.close()


def monitor_live(args: argparse.Namespace) -> LiveMonitor | None:
    """The monitor's :class:`LiveMonitor` for ``--foxglove``, or None."""
    port = foxglove_port(args)
    return None if port is None else LiveMonitor(port, getattr(args, "dbc", None))
