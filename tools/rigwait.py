"""The rig's wait for a road test's result, bounded once the plant has finished the test.

The plant repeats each result for :data:`sim.results.RESULT_WAIT_S` less a margin; a rig that
still lacks part of it that long after the plant went idle (``PLANT_Status.Mode`` road test ->
idle) will not get it, and says so then, instead of at the end of the whole test's timeout
(146 s for the 4.3 s bumpy road).
"""

from __future__ import annotations

import time
from typing import Any

from bridge.protocol import PlantMode
from sim.results import RESULT_WAIT_S
from tools.errors import BenchError

#: Signals of one whole PLANT_Result (7 frames of 2 values each).
RESULT_SIGNALS = 14


class ResultWait:
    """``pred()`` for :meth:`tools.rig.Rig.wait_for`: True once a new test's result is
    whole; raises :class:`BenchError` when the plant finished and it is still not.

    Parameters
    ----------
    rig : tools.rig.Rig
        Its ``results`` (TestId -> signals) and ``plant_mode``.
    before : set of int
        TestIds seen before the test was commanded.
    what : str
        The test, for the message.
    """

    def __init__(self, rig: Any, before: set[int], what: str,
                 wait_s: float = RESULT_WAIT_S) -> None:
        self.rig, self.before, self.what, self.wait_s = rig, before, what, wait_s
        self.running = False
        self.idle_since: float | None = None

    def __call__(self) -> bool:
        rig = self.rig
        if any(len(rig.results[t]) >= RESULT_SIGNALS for t in set(rig.results) - self.before):
            return True
        if rig.plant_mode == PlantMode.road_test:
            self.running, self.idle_since = True, None
        elif self.running and rig.plant_mode == PlantMode.idle:
            now = time.monotonic()
            if self.idle_since is None:
                self.idle_since = now
            elif now - self.idle_since > self.wait_s:
                got = max((len(rig.results[t]) for t in set(rig.results) - self.before),
                          default=0)
                raise BenchError(f"the plant finished {self.what} but {got} of "
                                 f"{RESULT_SIGNALS} result values arrived in {self.wait_s:g} s "
                                 "of repeats (PLANT_Result lost on the bus; plant.json has "
                                 "them)")
        return False
