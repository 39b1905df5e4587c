"""Errors raised by the CAN bridge.

Every error a user can fix derives from :class:`BridgeError`, so a command line can catch the
root and print one line. ``bridge`` depends on nothing else of ours, so these do not derive from
``tools.errors.BenchError``; the CLI commands translate them.
"""

from __future__ import annotations


class BridgeError(Exception):
    """Root of the bridge's errors: a problem the user can fix."""


class BusOpenError(BridgeError):
    """A CAN bus could not be opened.

    The message is one line: which interface, which channel, why, and how to fix it.
    """

    def __init__(self, interface: str | None, channel: object, reason: str, fix: str) -> None:
        self.interface = interface
        self.channel = channel
        self.reason = reason
        self.fix = fix
        super().__init__(
            f"cannot open CAN bus interface={interface!r} channel={channel!r}: {reason}; fix: {fix}"
        )
