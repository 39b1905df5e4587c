"""Seeded fault injection for any CAN bus: drop, delay, duplicate, corrupt, reorder, bursts, ...

:class:`FaultyBus` wraps a real ``can.BusABC`` (any python-can interface) and is itself one, so a
node started with ``--faults SPEC`` uses it like its plain bus. Faults apply on send (``tx``),
receive (``rx``) or both, to every frame or only to the IDs in ``ids=``. Every random draw comes
from a ``random.Random`` per fault kind, seeded from ``seed`` and the kind's name: a run is
reproducible, and changing one rate does not change which frames another kind hits.

Delays and reordering never block the caller and start no thread: held frames wait in a small
time-ordered heap that every ``send``/``recv``/:meth:`FaultyBus.poll` call flushes, so a delayed
transmit leaves on the node's next bus call (the tick loop calls often enough; call ``poll()``
when idle). Python-can has no fault injector; everything here is hand-written.

Spec syntax: :data:`bridge.fault_spec.SYNTAX` and the table in ``docs/faults.md``
(:meth:`bridge.fault_spec.FaultSpec.parse`).
"""

from __future__ import annotations

import heapq
import random
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import can

from bridge.fault_spec import _FD_LENGTHS, RATE_KINDS, STAT_KINDS, FaultSpec


@dataclass
class FaultEvent:
    """One injected fault: ``kind`` (a :data:`STAT_KINDS` name), ``t`` in s of the bus clock."""

    kind: str
    direction: str
    t: float
    arbitration_id: int
    detail: str = ""

    def fields(self) -> dict[str, Any]:
        """As keyword fields for ``McapLogger.log_event("fault", **event.fields())``."""
        return {"fault": self.kind, "direction": self.direction,
                "arbitration_id": self.arbitration_id, "detail": self.detail}


def clone(msg: can.Message, data: bytes | bytearray | None = None) -> can.Message:
    """A copy of ``msg`` with its own data buffer (optionally new ``data``, dlc following it)."""
    new = msg.data if data is None else data
    return can.Message(
        timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame, channel=msg.channel,
        dlc=msg.dlc if data is None else len(new), data=bytearray(new), is_fd=msg.is_fd,
        is_rx=msg.is_rx, bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
    )


@dataclass(order=True)
class _Pending:
    due: float
    seq: int
    direction: str = field(compare=False)
    msg: can.Message = field(compare=False)


class FaultyBus(can.BusABC):
    """A ``can.BusABC`` that applies a :class:`FaultSpec` to the frames of ``inner``.

    Parameters
    ----------
    inner
        The real bus; shut down with this one.
    spec
        A :class:`FaultSpec` or its text.
    on_fault
        Called with a :class:`FaultEvent` for every injected fault (e.g. to log it to MCAP).
    clock
        Time source in s (default ``time.monotonic``); due times of delayed frames and burst
        windows use it.
    """

    def __init__(
        self,
        inner: can.BusABC,
        spec: FaultSpec | str,
        on_fault: Callable[[FaultEvent], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        **kwargs: Any,
    ) -> None:
        self.inner = inner
        self.spec = FaultSpec.parse(spec) if isinstance(spec, str) else spec
        self.on_fault = on_fault
        self.clock = clock
        self.stats: Counter[str] = Counter({k: 0 for k in STAT_KINDS})
        self._rng = {k: random.Random(f"{self.spec.seed}:{k}")
                     for k in (*RATE_KINDS, "jitter", "bits")}
        self._lock = threading.RLock()
        self._heap: list[_Pending] = []
        self._held: dict[str, list[tuple[float, can.Message]]] = {"tx": [], "rx": []}
        self._ready: deque[can.Message] = deque()
        self._last: dict[tuple[str, int], bytes] = {}
        self._seq = 0
        self._t0 = clock()
        self.channel_info = f"faulty({inner.channel_info}; {self.spec})"
        self._can_protocol = inner.protocol
        super().__init__(channel=inner.channel_info,
                         can_filters=kwargs.pop("can_filters", None), **kwargs)

    # -- python-can interface -------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` through the faults (``tx``); delayed frames leave on a later call."""
        with self._lock:
            now = self.clock()
            self._check_gone(now)
            self._ingest(msg, "tx", now)
            self._flush(now, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            with self._lock:
                now = self.clock()
                self._check_gone(now)
                self._flush(now)
                if self._ready:
                    return self._ready.popleft(), False
                next_due = self._next_due("rx")
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            if next_due is not None:
                gap = max(0.0, next_due - now)
                wait = gap if wait is None else min(wait, gap)
            msg = self.inner.recv(timeout=wait)
            if msg is not None:
                with self._lock:
                    self._ingest(msg, "rx", self.clock())
            elif deadline is not None and time.monotonic() >= deadline:
                with self._lock:
                    self._flush(self.clock())
                    return (self._ready.popleft() if self._ready else None), False

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        self.inner.set_filters(filters)

    def poll(self) -> None:
        """Release every held frame that is due (call when the node is otherwise idle)."""
        with self._lock:
            self._flush(self.clock())

    @property
    def state(self) -> can.BusState:
        return self.inner.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.inner.state = new_state

    def shutdown(self) -> None:
        """Shut down ``inner``; frames still held count as ``discarded``."""
        if self._is_shutdown:
            return
        super().shutdown()
        with self._lock:
            n = len(self._heap) + len(self._ready) + sum(len(h) for h in self._held.values())
            self.stats["discarded"] += n
            self._heap.clear()
            self._ready.clear()
            for h in self._held.values():
                h.clear()
        self.inner.shutdown()

    # -- fault machinery --------------------------------------------------------------------
    def _check_gone(self, now: float) -> None:
        """``fail=D``: from D after opening, act like an interface that went down."""
        if self.spec.fail > 0.0 and now - self._t0 >= self.spec.fail:
            if not self.stats["fail"]:
                self._event("fail", "both", now, can.Message(arbitration_id=0))
            raise can.CanOperationError(f"bus gone: injected failure {self.spec.fail:g} s "
                                        "after opening (fault spec fail=)")

    def _hit(self, kind: str) -> bool:
        rate = getattr(self.spec, kind)
        return rate > 0.0 and self._rng[kind].random() < rate

    def _event(self, kind: str, direction: str, now: float, msg: can.Message, detail: str = ""
               ) -> None:
        self.stats[kind] += 1
        if self.on_fault is not None:
            self.on_fault(FaultEvent(kind, direction, now, msg.arbitration_id, detail))

    def _in_burst(self, now: float) -> bool:
        if self.spec.burst is None:
            return False
        length, period = self.spec.burst
        t = now - self._t0
        return t >= period and (t % period) < length

    def _push(self, due: float, direction: str, msg: can.Message) -> None:
        self._seq += 1
        heapq.heappush(self._heap, _Pending(due, self._seq, direction, msg))

    def _ingest(self, msg: can.Message, direction: str, now: float) -> None:
        spec = self.spec
        if not spec.affects(msg, direction):
            self.stats["unaffected"] += 1
            self._push(now, direction, msg)
            return
        self.stats["frames"] += 1
        key = (direction, msg.arbitration_id)
        previous = self._last.get(key)
        self._last[key] = bytes(msg.data)
        if self._in_burst(now):
            self._event("burst", direction, now, msg)
            return
        if self._hit("drop"):
            self._event("drop", direction, now, msg)
            return
        m = clone(msg)
        if self._hit("corrupt") and len(m.data):
            bit = self._rng["bits"].randrange(8 * len(m.data))
            m.data[bit // 8] ^= 1 << (bit % 8)
            self._event("corrupt", direction, now, m, f"bit {bit}")
        if self._hit("stale") and previous is not None:
            m = clone(m, previous)
            self._event("stale", direction, now, m)
        if self._hit("dlc") and len(m.data):
            n = len(m.data) - 1
            if m.is_fd:
                n = max(x for x in _FD_LENGTHS if x <= n)
            m = clone(m, m.data[:n])
            self._event("dlc", direction, now, m, f"length {n}")
        out = [m]
        if self._hit("dup"):
            out.append(clone(m))
            self._event("dup", direction, now, m)
        if self._hit("unknown"):
            data = bytes(self._rng["bits"].getrandbits(8) for _ in range(8))
            out.append(can.Message(timestamp=m.timestamp, arbitration_id=spec.unknown_id,
                                   is_extended_id=spec.unknown_id > 0x7FF, data=data,
                                   channel=m.channel))
            self._event("unknown", direction, now, m, f"id {spec.unknown_id:#x}")
        lag = spec.delay + (self._rng["jitter"].uniform(0.0, spec.jitter) if spec.jitter else 0.0)
        if lag > 0.0:
            self._event("delay", direction, now, m, f"{lag * 1e3:.3f} ms")
            if direction == "rx":
                for x in out:
                    x.timestamp += lag
        if self._hit("reorder"):
            self._event("reorder", direction, now, m)
            self._held[direction].extend((now + lag + spec.hold, x) for x in out)
            return
        for x in out:
            self._push(now + lag, direction, x)
        # frames held for reordering go right after this one
        for _, x in self._held[direction]:
            self._push(now + lag, direction, x)
        self._held[direction].clear()

    def _next_due(self, direction: str) -> float | None:
        dues = [p.due for p in self._heap if p.direction == direction]
        dues += [d for d, _ in self._held[direction]]
        return min(dues) if dues else None

    def _flush(self, now: float, timeout: float | None = None) -> None:
        for direction, held in self._held.items():
            late = [x for d, x in held if d <= now]
            if late:
                held[:] = [(d, x) for d, x in held if d > now]
                for x in late:
                    self._push(now, direction, x)
        while self._heap and self._heap[0].due <= now:
            p = heapq.heappop(self._heap)
            self.stats["delivered"] += 1
            if p.direction == "tx":
                self.inner.send(p.msg, timeout)
            else:
                self._ready.append(p.msg)


def wrap_bus(
    bus: can.BusABC,
    spec: str | FaultSpec | None,
    on_fault: Callable[[FaultEvent], None] | None = None,
) -> can.BusABC:
    """``bus`` itself when ``spec`` is empty/None, else a :class:`FaultyBus` around it."""
    if spec is None or (isinstance(spec, str) and not spec.strip()):
        return bus
    parsed = FaultSpec.parse(spec) if isinstance(spec, str) else spec
    return bus if parsed == replace(FaultSpec(), seed=parsed.seed) else FaultyBus(
        bus, parsed, on_fault)
