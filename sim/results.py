"""Road-test results of the plant node: metrics computed off the loop, sent and repeated.

A finished road test's metrics take tens of ms (many ticks), so a helper thread computes them
from the plant's trace; the loop sends them as ``PLANT_Result`` frames when they are ready
(:meth:`RoadResults.poll`, once a tick) and repeats them ``RESULT_REPEATS`` times 0.5 s apart
(10 s, 7 frames each time: nothing for the bus): a receiver that lost frames of an event gets
them on a repeat, even when many are lost; receivers merge by TestId. The rig waits for a
result at most :data:`RESULT_WAIT_S` after the plant went idle.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import fields
from typing import Any

import numpy as np

from bridge.clock import follow_main_priority
from sim.api import PlantModel
from sim.frames import result_frames
from sim.metrics import trace_metrics
from sim.plant import PlantTrace

RESULT_REPEATS = 20
REPEAT_S = 0.5
#: How long a receiver waits for a whole result once the plant has finished the test, s.
RESULT_WAIT_S = RESULT_REPEATS * REPEAT_S + 2.0


class RoadResults:
    """Results of the road tests (``results``: every one published, in order).

    Parameters
    ----------
    rate_hz : float
        The plant's tick rate, Hz.
    send : callable
        ``send(name, signals)``: encode and send one frame (the node's send path).
    event : callable
        ``event(kind, **fields)``: log an event.
    """

    def __init__(self, rate_hz: float, send: Callable[[str, dict[str, float]], None],
                 event: Callable[..., None]) -> None:
        self.rate_hz = rate_hz
        self._send, self._event = send, event
        self.results: list[dict[str, Any]] = []
        self._done: deque[tuple[dict[str, Any], PlantModel]] = deque()  # (result, its plant)
        self._repeat: tuple[dict[str, Any], int, float, int, PlantModel] | None = None
        self._threads: list[threading.Thread] = []

    def finish(self, plant: PlantModel, n_ticks: int, info: dict[str, Any]) -> None:
        """Compute the metrics of the first ``n_ticks`` of ``plant``'s trace in a helper.

        The trace is taken here, before the loop goes on (views, no copy): a road test started
        before the helper ran resets the plant's record.
        """
        whole = plant.trace()

        def work() -> None:
            follow_main_priority()
            tr = PlantTrace(**{f.name: getattr(whole, f.name)[:n_ticks]
                               for f in fields(PlantTrace)})
            metrics = trace_metrics(tr, plant.params, self.rate_hz)
            self._done.append(({**info, "metrics": metrics}, plant))

        t = threading.Thread(target=work, name="metrics", daemon=True)
        self._threads = [x for x in self._threads if x.is_alive()] + [t]
        t.start()

    def poll(self) -> None:
        """Send what is ready, else a repeat that is due (once a tick, from the loop)."""
        if self._done:
            self.publish()
        elif self._repeat is not None and time.monotonic() >= self._repeat[2]:
            metrics, test_id, _, left, plant = self._repeat
            self._send_result(plant, metrics, test_id)
            self._repeat = ((metrics, test_id, time.monotonic() + REPEAT_S, left - 1, plant)
                            if left > 1 else None)

    def publish(self) -> None:
        while self._done:
            result, plant = self._done.popleft()
            self.results.append(result)
            self._event("road_test_result", **result)
            test_id = int(result["test_id"])
            self._send_result(plant, result["metrics"], test_id)
            self._repeat = (result["metrics"], test_id, time.monotonic() + REPEAT_S,
                            RESULT_REPEATS, plant)

    def wait(self, timeout: float = 2.0) -> None:
        """Publish results still being computed (at stop), waiting at most ``timeout`` s."""
        end = time.monotonic() + timeout
        for t in self._threads:
            t.join(max(0.0, end - time.monotonic()))
        self.publish()

    def _send_result(self, plant: PlantModel, m: dict[str, Any], test_id: int) -> None:
        loads = np.asarray(plant.params.static_wheel_loads()) * np.asarray(m["rms_eta"])
        for signals in result_frames(m, loads, test_id):
            self._send("PLANT_Result", signals)


def frame_stats(st: Any, sent: dict[str, int]) -> dict[str, Any]:
    """The node's frame counters for its stats: ``sent``, ``received``, ``e2e_errors``, ``lost``
    per message, from the codec's :class:`bridge.codec.CodecStats` ``st``."""
    msgs = st.messages.items()
    return {"sent": dict(sent), "received": {n: s.frames for n, s in msgs if s.frames},
            "e2e_errors": {n: s.crc_error + s.repeated + s.wrong_length + s.decode_error
                           for n, s in msgs if s.frames},
            "lost": {n: s.lost for n, s in msgs if s.lost}}
