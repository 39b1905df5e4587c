"""Fault injection and authentication options of ``bench sim`` and ``bench control``.

- ``--faults SPEC``: the node's bus wrapped in :class:`bridge.faults.FaultyBus` (seeded); every
  injected fault goes to the MCAP as a ``fault`` event (:class:`FaultRecorder`) and the counts to
  the ``--stats`` JSON (:func:`fault_stats`).
- Authentication (:mod:`bridge.auth`, :mod:`bridge.guardbus`): a node authenticates what it
  sends and refuses what fails when it has a key: ``$SUSPENSION_BENCH_AUTH_KEY`` (``bench run``
  hands each node the run's key that way) or ``--auth-key-file FILE`` (a key shared with a
  device). Without a key, or with ``--no-auth``, it says so in one line and runs the control
  plane unauthenticated. Either way the second-talker watch runs; what it and the verifier find
  goes to the node (:class:`GuardHooks`): fault flag, event, the test's integrity record.
- :data:`EXIT_BUS_GONE`: exit code of a node whose bus failed while running.
"""

from __future__ import annotations

import argparse
from typing import Any

import can

from bridge.authkey import AuthKey, load_auth_key
from bridge.codec import Codec
from bridge.fault_spec import FaultSpec
from bridge.faults import FaultEvent, FaultyBus
from bridge.guardbus import GuardBus
from tools.errors import BenchError

EXIT_BUS_GONE = 4


def add_guard_arguments(p: argparse.ArgumentParser) -> None:
    """``--faults``, ``--auth-key-file``, ``--no-auth``."""
    p.add_argument("--faults", default=None, metavar="SPEC",
                   help="inject faults on this node's bus (bridge.faults syntax, e.g. "
                   "drop=0.05,ids=0x18-0x1A,direction=rx,seed=1; see docs/faults.md)")
    add_auth_arguments(p)


def add_auth_arguments(p: argparse.ArgumentParser) -> None:
    """``--auth-key-file FILE`` and ``--no-auth``."""
    p.add_argument("--auth-key-file", default=None, metavar="FILE",
                   help="authenticate the control plane with this key (hex, >= 32 digits; "
                   "default: $SUSPENSION_BENCH_AUTH_KEY, which bench run sets)")
    p.add_argument("--no-auth", action="store_true",
                   help="no authentication (a third-party device that does not sign its "
                   "frames): anyone on the bus can command the bench")


def check_faults(spec: str | None) -> FaultSpec | None:
    """The parsed ``--faults`` (None when absent); ``BenchError`` naming the problem."""
    if spec is None or not spec.strip():
        return None
    try:
        return FaultSpec.parse(spec)
    except ValueError as exc:
        raise BenchError(f"--faults {spec!r}: {exc}") from None


def auth_key(args: argparse.Namespace) -> AuthKey | None:
    """The key of ``--auth-key-file`` or the environment, None with ``--no-auth`` or none."""
    if getattr(args, "no_auth", False):
        if getattr(args, "auth_key_file", None) is not None:
            raise BenchError("--no-auth and --auth-key-file: expected one of them")
        return None
    try:
        return load_auth_key(getattr(args, "auth_key_file", None))
    except (ValueError, FileNotFoundError) as exc:
        raise BenchError(f"--auth-key-file: {exc}") from None


def unauthenticated_warning(command: str) -> str:
    """The one line a node or run prints when it runs without authentication."""
    return (f"bench {command}: warning: control plane NOT authenticated (--no-auth or no key): "
            "any node on this bus can command the bench")


class GuardHooks:
    """:class:`bridge.guardbus.GuardBus` callbacks: refused frames logged with their reason
    (``auth_mac``, ...), alarms passed to the node's ``note_intruder`` once both are set."""

    def __init__(self) -> None:
        self.log: Any = None
        self.node: Any = None

    def on_reject(self, msg: can.Message, reason: str) -> None:
        if self.node is not None:
            self.node.rx_frames += 1  # handed to the node's log, not to the node
        if self.log is not None:
            self.log.log_frame(msg, "rx", f"auth_{reason}")

    def on_alarm(self, kind: str, fields: dict[str, Any]) -> None:
        event = kind != "auth_reject" or int(fields.get("count", 1)) % 100 == 1
        if self.node is not None:
            self.node.note_intruder(kind, event, **fields)


def guard_bus(bus: Any, codec: Codec, key: AuthKey | None, hooks: GuardHooks | None = None
              ) -> GuardBus:
    """``bus`` behind the authentication and the second-talker watch of ``codec.node``."""
    assert codec.node is not None
    return GuardBus(bus, codec.node, key, fd=codec.fd,
                    on_reject=None if hooks is None else hooks.on_reject,
                    on_alarm=None if hooks is None else hooks.on_alarm)


class FaultRecorder:
    """``on_fault`` callback: each :class:`FaultEvent` as a ``fault`` event once ``log`` is set."""

    def __init__(self) -> None:
        self.log: Any = None

    def __call__(self, ev: FaultEvent) -> None:
        if self.log is not None:
            self.log.log_event("fault", t_bus=ev.t, **ev.fields())


def faulty_of(bus: Any) -> FaultyBus | None:
    """The :class:`FaultyBus` inside a GuardBus or NodeBus (or the bus itself), if any."""
    for _ in range(4):
        if isinstance(bus, FaultyBus):
            return bus
        bus = bus.__dict__.get("bus") if hasattr(bus, "__dict__") else None
        if bus is None:
            return None
    return None


def fault_stats(bus: Any) -> dict[str, Any] | None:
    """``{"spec": .., counts..}`` of the node's FaultyBus, or None without ``--faults``."""
    fb = faulty_of(bus)
    if fb is None:
        return None
    return {"spec": str(fb.spec), **{k: int(v) for k, v in fb.stats.items()}}


def codec_verdicts(codec: Codec) -> dict[str, Any]:
    """Per-message verdict counts (frames seen only) and the unknown-ID total."""
    out: dict[str, Any] = {}
    for name, s in codec.stats.messages.items():
        if s.frames:
            out[name] = {"ok": s.ok, "counter_jump": s.counter_jump, "repeated": s.repeated,
                         "crc_error": s.crc_error, "wrong_length": s.wrong_length,
                         "decode_error": s.decode_error, "lost": s.lost}
    return {"messages": out, "unknown_ids": int(sum(codec.stats.unknown_ids.values()))}


def guard_stats(bus: Any, codec: Codec) -> dict[str, Any]:
    """What the ``--stats`` JSON gets from this module: faults, verdicts, authentication."""
    out: dict[str, Any] = {"faults": fault_stats(bus), "verdicts": codec_verdicts(codec)}
    out["auth"] = bus.stats() if isinstance(bus, GuardBus) else None
    return out


def bus_gone_message(node: str, exc: BaseException) -> str:
    """One line for a bus that failed while running (``bench sim: bus error: ...``)."""
    text = str(exc).strip() or type(exc).__name__
    return f"bench {node}: bus error: {text}; forces zero, logs closed"
