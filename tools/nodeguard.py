"""Fault injection and SecOC options of the node commands (``bench sim``, ``bench control``).

- ``--faults SPEC``: the node's bus wrapped in :class:`bridge.faults.FaultyBus` (seeded); every
  injected fault goes to the MCAP as a ``fault`` event (:class:`FaultRecorder`) and the counts to
  the ``--stats`` JSON (:func:`fault_stats`).
- ``--secoc`` / ``--secoc-key-file FILE``: authenticated actuator frames (``ACT_*``, profile
  ``classic-act`` of :mod:`bridge.secoc`, data ID = frame ID). The controller signs
  (:class:`ActSigner`), the plant verifies (:class:`ActVerifier`) and drops what fails. Where the
  bytes go is in ``dbc/suspension.dbc`` (comments of ``ACT_*``): the E2E frame of 37 bits fills
  bytes 0..4, byte 5 carries the freshness value's low 8 bits, bytes 6..7 the 16-bit MAC; the
  E2E CRC is computed with bytes 5..7 zero (E2E inside, SecOC outside, as in AUTOSAR), so the
  receiver verifies first and decodes the frame with the trailer zeroed.
- :data:`EXIT_BUS_GONE`: exit code of a node whose bus failed while running.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from typing import Any

import can

from bridge.codec import Codec
from bridge.fault_spec import FaultSpec
from bridge.faults import FaultEvent, FaultyBus
from bridge.protocol import ACT
from bridge.secoc import SecOcSigner, SecOcVerifier, load_key, protect_message, verify_message
from tools.errors import BenchError

EXIT_BUS_GONE = 4
SECOC_PROFILE = "classic-act"


def add_guard_arguments(p: argparse.ArgumentParser) -> None:
    """``--faults``, ``--secoc``, ``--secoc-key-file``."""
    p.add_argument("--faults", default=None, metavar="SPEC",
                   help="inject faults on this node's bus (bridge.faults syntax, e.g. "
                   "drop=0.05,ids=0x18-0x1A,direction=rx,seed=1; see docs/faults.md)")
    p.add_argument("--secoc", action="store_true",
                   help="authenticated ACT_* frames, key from $SUSPENSION_BENCH_SECOC_KEY")
    p.add_argument("--secoc-key-file", default=None, metavar="FILE",
                   help="authenticated ACT_* frames, key (hex) from FILE (implies --secoc)")


def check_faults(spec: str | None) -> FaultSpec | None:
    """The parsed ``--faults`` (None when absent); ``BenchError`` naming the problem."""
    if spec is None or not spec.strip():
        return None
    try:
        return FaultSpec.parse(spec)
    except ValueError as exc:
        raise BenchError(f"--faults {spec!r}: {exc}") from None


def secoc_key(args: argparse.Namespace) -> bytes | None:
    """The SecOC key when ``--secoc``/``--secoc-key-file`` is given, else None."""
    key_file = getattr(args, "secoc_key_file", None)
    if key_file is None and not getattr(args, "secoc", False):
        return None
    if getattr(args, "fd", False):
        raise BenchError("--secoc: not supported with --fd (SecOC signs the classic ACT_* "
                         "frames only; drop --secoc or --fd)")
    try:
        return load_key(key_file)
    except (ValueError, FileNotFoundError) as exc:
        raise BenchError(f"--secoc: {exc}") from None


class FaultRecorder:
    """``on_fault`` callback: each :class:`FaultEvent` as a ``fault`` event once ``log`` is set."""

    def __init__(self) -> None:
        self.log: Any = None

    def __call__(self, ev: FaultEvent) -> None:
        if self.log is not None:
            self.log.log_event("fault", t_bus=ev.t, **ev.fields())


def faulty_of(bus: Any) -> FaultyBus | None:
    """The :class:`FaultyBus` inside a NodeBus (or the bus itself), if any."""
    for b in (bus, getattr(bus, "bus", None)):
        if isinstance(b, FaultyBus):
            return b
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


class ActSigner:
    """Controller side: protects each ``ACT_*`` frame with its own freshness counter."""

    def __init__(self, key: bytes, codec: Codec) -> None:
        self._by_id = {codec.frame_id(n): SecOcSigner(key, codec.frame_id(n), SECOC_PROFILE)
                       for n in ACT}
        self.signed = 0

    def __call__(self, msg: can.Message) -> can.Message:
        signer = self._by_id.get(msg.arbitration_id)
        if signer is None:
            return msg
        self.signed += 1
        return protect_message(msg, signer)


class ActVerifier:
    """Plant side: :meth:`check` returns the frame to decode (trailer zeroed) or None."""

    def __init__(self, key: bytes, codec: Codec, names: Iterable[str] = ACT) -> None:
        self._by_id = {codec.frame_id(n): (n, SecOcVerifier(key, codec.frame_id(n),
                                                            SECOC_PROFILE)) for n in names}

    def check(self, msg: can.Message) -> tuple[can.Message | None, str, str | None]:
        """``(message or None, reason, name)``; frames of other IDs pass with reason ``"ok"``."""
        entry = self._by_id.get(msg.arbitration_id)
        if entry is None or msg.is_extended_id:
            return msg, "ok", None
        name, verifier = entry
        ok, plain, reason = verify_message(msg, verifier)
        return (plain if ok else None), reason, name

    def stats(self) -> dict[str, Any]:
        """Verdict counts per actuator frame and in total."""
        per = {name: dict(v.counts) for name, v in self._by_id.values()}
        total = {k: sum(c[k] for c in per.values()) for k in ("ok", "length", "freshness", "mac")}
        return {"profile": SECOC_PROFILE, "total": total, "messages": per}


def guard_stats(bus: Any, codec: Codec, secoc: ActVerifier | ActSigner | None) -> dict[str, Any]:
    """What the ``--stats`` JSON gets from this module: faults, verdicts, SecOC."""
    out: dict[str, Any] = {"faults": fault_stats(bus), "verdicts": codec_verdicts(codec)}
    if isinstance(secoc, ActVerifier):
        out["secoc"] = secoc.stats()
    elif isinstance(secoc, ActSigner):
        out["secoc"] = {"profile": SECOC_PROFILE, "signed": secoc.signed}
    else:
        out["secoc"] = None
    return out


def bus_gone_message(node: str, exc: BaseException) -> str:
    """One line for a bus that failed while running (``bench sim: bus error: ...``)."""
    text = str(exc).strip() or type(exc).__name__
    return f"bench {node}: bus error: {text}; forces zero, logs closed"
