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
import sys
from collections.abc import Sequence

import tools
from bridge.errors import BridgeError
from tools.errors import BenchError

EXIT_USAGE = 2
#: Errors a user can fix: printed as one line, exit code 2.
USER_ERRORS = (BenchError, BridgeError, ValueError, FileNotFoundError, IsADirectoryError,
               PermissionError)


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every discovered subcommand."""
    parser = argparse.ArgumentParser(
        prog="bench",
        description="suspension-bench: full-car active suspension HIL bench over CAN",
    )
    subparsers = parser.add_subparsers(title="subcommands", dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(tools.__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            module = importlib.import_module(f"tools.{info.name}")
            module.add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
