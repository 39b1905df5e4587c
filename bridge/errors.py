"""The project's exceptions: one root, :class:`BenchError`, as python-can has ``CanError``.

Every error this project raises on purpose derives from :class:`BenchError` (a problem the user
can fix: a bad file, an impossible option, a bus that won't open, a plant that went silent), so a
program using the bench catches one class and the command line prints one line for any of them.
Errors that are also a kind of built-in error derive from both (``LineDamageError`` is a
``ValueError`` too). The root lives here because ``bridge`` depends on nothing else of ours;
``tools.errors`` and the packages' ``__init__`` re-export it.
"""

from __future__ import annotations


class BenchError(Exception):
    """Root of every error of the bench: a problem the user can fix."""


class BridgeError(BenchError):
    """Root of the CAN bridge's errors."""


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
