"""One-off work of a node (writing its model file) in a helper thread, off the loop's tick.

:class:`Background` runs a callable in a daemon thread and hands its error back at
:meth:`Background.wait`. Written by hand: a few lines around :class:`threading.Thread`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class Background:
    """At most one piece of work at a time; :meth:`wait` joins it and re-raises its error."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def start(self, work: Callable[[], object]) -> None:
        """Run ``work`` in a helper thread (after the previous piece has ended)."""
        self.wait()

        def run() -> None:
            try:
                work()
            except (OSError, ValueError) as exc:  # the caller's to report, at wait()
                self._error = exc

        self._thread = threading.Thread(target=run, name=self.name, daemon=True)
        self._thread.start()

    def wait(self) -> None:
        """Wait for the work to end; re-raise its ``OSError`` or ``ValueError``."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._error is not None:
            err, self._error = self._error, None
            raise err
