"""The ``bench`` command line.

One module per subcommand under ``tools/`` named ``cmd_<name>.py``, each exposing
``add_subparser(subparsers)`` that registers its parser and sets ``func`` (cantools' layout).
Subcommands are discovered, so adding one never edits this file.

Errors a user can fix (bad files, bad values) are raised as :class:`ValueError`,
:class:`FileNotFoundError`, :class:`tools.errors.BenchError` or
:class:`bridge.errors.BridgeError` and printed as one line with
exit code 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys
from collections.abc import Sequence

import tools
from bridge.errors import BridgeError
from tools.errors import BenchError

EXIT_USAGE = 2
#: Errors a user can fix: printed as one line, exit code 2.
USER_ERRORS = (BenchError, BridgeError, ValueError, FileNotFoundError, IsADirectoryError,
               NotADirectoryError, FileExistsError, PermissionError)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Build the top-level parser with every discovered subcommand, or only ``command``'s.

    ``bench sim ...`` imports only ``tools.cmd_sim``: every subcommand module imports its own
    heavy dependencies (scipy, python-control, matplotlib), and importing all of them made each
    node process start twice as slowly (13.6 s against 6.7 s for both nodes' modules on a loaded
    host; far more under User-Mode Linux, where every file lookup is a trapped system call).
    """
    parser = argparse.ArgumentParser(
        prog="bench",
        description="suspension-bench: full-car active suspension HIL bench over CAN",
    )
    parser.add_argument("-V", "--version", action=_VersionAction, nargs=0,
                        help="print the versions of the bench, python-can and cantools")
    subparsers = parser.add_subparsers(title="subcommands", dest="command", metavar="COMMAND")
    names = sorted(m.name for m in pkgutil.iter_modules(tools.__path__)
                   if m.name.startswith("cmd_"))
    if command is not None and f"cmd_{command}" in names:
        names = [f"cmd_{command}"]
    for name in names:
        importlib.import_module(f"tools.{name}").add_subparser(subparsers)
    if command is not None and len(names) == 1 and command not in subparsers.choices:
        return build_parser()  # the module registers another name: build them all
    return parser


def version_text() -> str:
    """``bench X.Y.Z (python-can A, cantools B)``: the installed versions."""
    from importlib.metadata import PackageNotFoundError, version

    def ver(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "not installed"

    return (f"bench {ver('suspension-bench')} (python-can {ver('python-can')}, "
            f"cantools {ver('cantools')}, Python {sys.version.split()[0]})")


class _VersionAction(argparse.Action):
    """``--version``: :func:`version_text`, looked up only when asked (not at every start)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(version_text())
        parser.exit()


def main(argv: Sequence[str] | None = None, *, standalone: bool = False) -> int:
    """Run the CLI; returns the process exit code.

    ``standalone``: this process is the ``bench`` program (:func:`entry`), so nothing else in it
    can be at the other end of python-can's in-process virtual bus
    (:func:`tools.checks.bus_reaches_peers`).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["--version"], ["-V"]):  # before importing every subcommand
        print(version_text())
        return 0
    first = argv[0] if argv and not argv[0].startswith("-") else None
    parser = build_parser(first)
    args = parser.parse_args(argv)
    args.standalone = standalone
    if not hasattr(args, "func"):
        parser.print_help()
        return EXIT_USAGE
    try:
        rc = args.func(args)
    except USER_ERRORS as exc:
        print(f"bench {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"bench {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


def entry() -> None:
    """The ``bench`` console script: :func:`main`, then exit without a second Ctrl-C window.

    Once ``main`` returns, every log is closed; a second SIGINT (a terminal's Ctrl-C reaches a
    node and also ``bench run``, which then stops its nodes) during interpreter teardown would
    otherwise kill the process by the signal (exit -2) instead of its own exit code.
    """
    rc = main(standalone=True)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(rc)


if __name__ == "__main__":
    entry()
