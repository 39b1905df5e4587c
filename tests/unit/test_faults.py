"""bridge.faults on python-can's in-process ``virtual`` interface: exact, seeded behaviour."""

from __future__ import annotations

import itertools
import math
import threading
import time
import uuid
from collections.abc import Iterator

import can
import pytest

from bridge.fault_spec import FaultSpec
from bridge.faults import FaultEvent, FaultyBus, wrap_bus

N = 20_000


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def channel() -> str:
    return f"faults-{uuid.uuid4().hex}"


def frame(i: int, arb: int = 0x18, n: int = 8) -> can.Message:
    return can.Message(arbitration_id=arb, is_extended_id=False,
                       data=i.to_bytes(4, "little") + bytes(n - 4))


def index(msg: can.Message) -> int:
    return int.from_bytes(msg.data[:4], "little")


def drain(bus: can.BusABC) -> Iterator[can.Message]:
    while (m := bus.recv(timeout=0)) is not None:
        yield m


def run_rx(channel: str, spec: str, n: int = N, clock: FakeClock | None = None,
           events: list[FaultEvent] | None = None) -> tuple[list[can.Message], FaultyBus]:
    """Send ``n`` frames on a plain bus, receive them through a FaultyBus (rx faults)."""
    tx = can.Bus(interface="virtual", channel=channel)
    kw = {} if clock is None else {"clock": clock}
    rx = FaultyBus(can.Bus(interface="virtual", channel=channel), spec,
                   on_fault=None if events is None else events.append, **kw)
    got: list[can.Message] = []
    try:
        for i in range(n):
            if clock is not None:
                clock.t = (i + 0.5) * 1e-3  # mid-tick: no float ties at window edges
            tx.send(frame(i))
            got.extend(drain(rx))
        if clock is not None:
            clock.t += 1.0
        got.extend(drain(rx))
    finally:
        tx.shutdown()
        rx.shutdown()
    return got, rx


def within_binomial(k: int, n: int, p: float, z: float = 4.5) -> bool:
    return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p))


# -- spec -----------------------------------------------------------------------------------
def test_parse_full_spec_and_round_trip() -> None:
    s = FaultSpec.parse("drop=0.05,delay=2ms,dup=0.01,corrupt=1%,reorder=0.01,burst=50ms@1s,"
                        "seed=3,ids=0x100-0x10F|0x18,direction=rx,jitter=500us")
    assert (s.drop, s.delay, s.dup, s.corrupt, s.reorder) == (0.05, 0.002, 0.01, 0.01, 0.01)
    assert s.burst == (0.05, 1.0) and s.seed == 3 and s.direction == "rx"
    assert s.ids == ((0x100, 0x10F), (0x18, 0x18)) and s.jitter == pytest.approx(5e-4)
    assert FaultSpec.parse(str(s)) == s


@pytest.mark.parametrize(("text", "names"), [
    ("drop=2", "drop='2'"), ("drop=x", "drop='x'"), ("delay=3", "delay='3'"),
    ("delay=-1ms", "delay='-1ms'"), ("foo=1", "'foo'"), ("burst=1s@50ms", "burst="),
    ("burst=50ms", "burst="), ("ids=0x10-0x5", "ids="), ("direction=up", "direction="),
    ("drop", "'drop'"), ("seed=abc", "seed="), ("drop=0.1,drop=0.2", "drop given twice"),
])
def test_bad_spec_names_key_and_syntax(text: str, names: str) -> None:
    with pytest.raises(ValueError, match="syntax: comma-separated") as exc:
        FaultSpec.parse(text)
    assert names in str(exc.value)


def test_wrap_bus_without_faults_is_the_bus(channel: str) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        assert wrap_bus(bus, None) is bus and wrap_bus(bus, " ") is bus
        assert wrap_bus(bus, "seed=4") is bus
        assert isinstance(wrap_bus(bus, "drop=0.1"), FaultyBus)
    finally:
        bus.shutdown()


# -- rates ----------------------------------------------------------------------------------
@pytest.mark.parametrize("p", [0.01, 0.05, 0.2])
def test_drop_rate_within_binomial_bounds(channel: str, p: float) -> None:
    got, bus = run_rx(channel, f"drop={p},seed=11")
    dropped = N - len(got)
    assert dropped == bus.stats["drop"]
    assert within_binomial(dropped, N, p), (dropped, N * p)
    idx = [index(m) for m in got]
    assert idx == sorted(set(idx))  # no reordering, no duplicates


def test_dup_and_unknown_rates(channel: str) -> None:
    got, bus = run_rx(channel, "dup=0.05,unknown=0.02,seed=5")
    known = [m for m in got if m.arbitration_id == 0x18]
    unknown = [m for m in got if m.arbitration_id == 0x7FF]
    assert len(known) == N + bus.stats["dup"] and len(unknown) == bus.stats["unknown"]
    assert within_binomial(bus.stats["dup"], N, 0.05)
    assert within_binomial(bus.stats["unknown"], N, 0.02)
    assert {index(m) for m in known} == set(range(N))


def test_corrupt_flips_exactly_one_bit(channel: str) -> None:
    got, bus = run_rx(channel, "corrupt=0.05,seed=2")
    assert len(got) == N
    flipped = 0
    for i, m in enumerate(got):
        diff = int.from_bytes(bytes(a ^ b for a, b in zip(m.data, frame(i).data, strict=True)),
                              "little")
        assert diff.bit_count() in (0, 1)
        flipped += diff.bit_count()
    assert flipped == bus.stats["corrupt"] and within_binomial(flipped, N, 0.05)


def test_stale_repeats_previous_data_and_dlc_truncates(channel: str) -> None:
    got, bus = run_rx(channel, "stale=0.05,seed=9", n=5000)
    stale = [i for i, m in enumerate(got) if i > 0 and index(m) == i - 1]
    assert len(stale) == bus.stats["stale"] > 0 and within_binomial(len(stale), 5000, 0.05)
    got, bus = run_rx(channel, "dlc=0.1,seed=9", n=5000)
    short = [m for m in got if len(m.data) == 7 and m.dlc == 7]
    assert len(short) == bus.stats["dlc"] and within_binomial(len(short), 5000, 0.1)


def test_dlc_on_fd_goes_to_next_valid_length(channel: str) -> None:
    tx = can.Bus(interface="virtual", channel=channel)
    rx = FaultyBus(can.Bus(interface="virtual", channel=channel), "dlc=1")
    try:
        for n, want in ((64, 48), (12, 8), (8, 7)):
            tx.send(can.Message(arbitration_id=0x14, is_fd=True, data=bytes(n),
                                is_extended_id=False))
            m = rx.recv(timeout=1.0)
            assert m is not None and len(m.data) == want
    finally:
        tx.shutdown()
        rx.shutdown()


def test_seeded_runs_repeat_and_seeds_differ(channel: str) -> None:
    spec = "drop=0.05,dup=0.02,corrupt=0.02,stale=0.01,reorder=0.02,unknown=0.01,seed={}"
    a, _ = run_rx(channel, spec.format(1), n=3000)
    b, _ = run_rx(channel, spec.format(1), n=3000)
    c, _ = run_rx(channel, spec.format(2), n=3000)
    key = [(m.arbitration_id, bytes(m.data)) for m in a]
    assert key == [(m.arbitration_id, bytes(m.data)) for m in b]
    assert key != [(m.arbitration_id, bytes(m.data)) for m in c]


def test_ids_and_direction_restrict_the_faults(channel: str) -> None:
    got, bus = run_rx(channel, "drop=1,ids=0x100-0x10F", n=500)
    assert len(got) == 500 and bus.stats["unaffected"] == 500 and bus.stats["drop"] == 0
    got, bus = run_rx(channel, "drop=1,direction=tx", n=500)
    assert len(got) == 500 and bus.stats["drop"] == 0
    got, bus = run_rx(channel, "drop=1,ids=0x18", n=500)
    assert got == [] and bus.stats["drop"] == 500


# -- timing ---------------------------------------------------------------------------------
def test_burst_drops_everything_in_its_window(channel: str) -> None:
    got, bus = run_rx(channel, "burst=50ms@1s", n=3500, clock=FakeClock())
    lost = set(range(3500)) - {index(m) for m in got}
    want = {i for i in range(3500) if i >= 1000 and (i % 1000) < 50}
    assert lost == want and bus.stats["burst"] == 150


def test_reorder_actually_reorders_and_loses_nothing(channel: str) -> None:
    got, bus = run_rx(channel, "reorder=0.05,seed=4", n=4000, clock=FakeClock())
    idx = [index(m) for m in got]
    assert sorted(idx) == list(range(4000))
    swaps = sum(1 for a, b in itertools.pairwise(idx) if a > b)
    # a run of held frames goes out behind the next passing one: one descent per run
    assert 0 < swaps <= bus.stats["reorder"]
    assert max(abs(pos - i) for pos, i in enumerate(idx)) <= 3
    assert within_binomial(bus.stats["reorder"], 4000, 0.05)


def test_reorder_hold_releases_a_lone_frame(channel: str) -> None:
    clock = FakeClock()
    tx = can.Bus(interface="virtual", channel=channel)
    rx = FaultyBus(can.Bus(interface="virtual", channel=channel), "reorder=1,hold=20ms",
                   clock=clock)
    try:
        tx.send(frame(0))
        assert rx.recv(timeout=0) is None
        clock.t = 0.021
        m = rx.recv(timeout=0)
        assert m is not None and index(m) == 0
    finally:
        tx.shutdown()
        rx.shutdown()


def test_rx_delay_within_tolerance_and_does_not_block(channel: str) -> None:
    tx = can.Bus(interface="virtual", channel=channel)
    rx = FaultyBus(can.Bus(interface="virtual", channel=channel), "delay=10ms,jitter=2ms,seed=1")
    lags = []
    try:
        for i in range(50):
            tx.send(frame(i))
            t0 = time.monotonic()
            assert rx.recv(timeout=0) is None  # in the inner queue, not yet due: no wait
            m = rx.recv(timeout=0.1)
            assert m is not None and index(m) == i
            lags.append(time.monotonic() - t0)
    finally:
        tx.shutdown()
        rx.shutdown()
    # never early; late only by scheduling (the median bound is loose for loaded CI machines)
    assert min(lags) >= 0.010 - 1e-4 and sorted(lags)[25] < 0.012 + 0.015, lags
    assert rx.stats["delay"] == 50


def test_tx_delay_leaves_on_a_later_call(channel: str) -> None:
    rx = can.Bus(interface="virtual", channel=channel)
    tx = FaultyBus(can.Bus(interface="virtual", channel=channel), "delay=10ms,direction=tx")
    try:
        t0 = time.monotonic()
        tx.send(frame(7))
        assert rx.recv(timeout=0) is None  # send returned without sending it
        while rx.recv(timeout=0) is None:
            tx.poll()
            assert time.monotonic() - t0 < 30.0  # a hang guard on a loaded host
        assert time.monotonic() - t0 >= 0.010
    finally:
        tx.shutdown()
        rx.shutdown()


# -- bookkeeping ----------------------------------------------------------------------------
def test_stats_add_up_and_events_match(channel: str) -> None:
    events: list[FaultEvent] = []
    spec = ("drop=0.05,dup=0.03,corrupt=0.02,stale=0.02,dlc=0.02,unknown=0.02,reorder=0.02,"
            "burst=20ms@1s,delay=1ms,seed=8,ids=0x18")
    threads = threading.active_count()
    got, bus = run_rx(channel, spec, n=6000, clock=FakeClock(), events=events)
    assert threading.active_count() == threads  # no helper thread
    s = bus.stats
    assert s["frames"] == 6000 and s["discarded"] == 0
    assert s["delivered"] == len(got) == 6000 - s["drop"] - s["burst"] + s["dup"] + s["unknown"]
    by_kind: dict[str, int] = {}
    for e in events:
        by_kind[e.kind] = by_kind.get(e.kind, 0) + 1
        assert e.direction == "rx" and e.arbitration_id == 0x18
    for kind in ("drop", "dup", "corrupt", "stale", "dlc", "unknown", "reorder", "burst", "delay"):
        assert by_kind.get(kind, 0) == s[kind] > 0, kind
    assert set(events[0].fields()) == {"fault", "direction", "arbitration_id", "detail"}


def test_shutdown_filters_and_state_delegate(channel: str) -> None:
    inner = can.Bus(interface="virtual", channel=channel)
    tx = can.Bus(interface="virtual", channel=channel)
    bus = FaultyBus(inner, "delay=1s", can_filters=[{"can_id": 0x18, "can_mask": 0x7FF}])
    try:
        assert inner.filters == [{"can_id": 0x18, "can_mask": 0x7FF}]
        assert bus.state == inner.state and "faulty(" in str(bus)
        tx.send(frame(1, arb=0x19))
        tx.send(frame(2))
        assert bus.recv(timeout=0.01) is None  # 0x19 filtered, 0x18 held for 1 s
    finally:
        tx.shutdown()
        bus.shutdown()
    assert bus.stats["discarded"] == 1
    assert inner._is_shutdown
    bus.shutdown()  # twice is fine
