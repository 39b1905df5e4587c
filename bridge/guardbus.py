"""A node's bus with the authenticated control plane and the second-talker watch in front.

:class:`GuardBus` wraps a node's bus (:class:`bridge.bus.NodeBus`): ``send`` signs what the node
sends (:class:`bridge.auth.AuthSigner`: a MAC in the frame, or the tag and sync frames around
it), ``recv`` hands the node only frames that verify (:class:`bridge.auth.AuthVerifier`; a tagged
frame once its tag came) and frames of unauthenticated IDs. Every E2E-valid frame received, good
or refused, goes through a :class:`bridge.talkers.TalkerWatch`. What it refuses or finds goes to
two callbacks, so the node logs it and marks its test: ``on_reject(msg, reason)`` for each
refused frame, ``on_alarm(kind, fields)`` for a forged frame (``auth_reject``) or a second talker
(``second_talker``). Without a key it only watches.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any

import can

from bridge import e2e
from bridge.auth import FORGED, AuthPlan, AuthSigner, AuthVerifier
from bridge.authkey import AuthKey
from bridge.dbc import load_specs
from bridge.talkers import TalkerWatch

#: Refused or held frames one ``recv(0)`` reads at most before it returns None (a flood).
MAX_REFUSED_PER_CALL = 1000

Reject = Callable[[can.Message, str], None]
Alarm = Callable[[str, dict[str, Any]], None]


class GuardBus:
    """``bus`` for ``node`` (``PLANT``, ``CONTROLLER``, ``RIG``); see the module docstring."""

    def __init__(self, bus: Any, node: str, key: AuthKey | None, *, fd: bool = False,
                 on_reject: Reject | None = None, on_alarm: Alarm | None = None) -> None:
        self.bus = bus
        self.node = node
        plan = AuthPlan(fd)
        self.signer = None if key is None else AuthSigner(key, plan, node)
        self.verifier = None if key is None else AuthVerifier(key, plan, node)
        specs = load_specs(fd=fd)
        watched = {s.frame_id: s for s in specs.values()
                   if node in s.receivers and s.cycle_time_s is not None
                   and not s.is_extended_id and s.senders[0] != node}
        self._e2e = {i: (s.length, e2e.data_id_state(s.data_id)) for i, s in watched.items()}
        self._names = {i: s.name for i, s in watched.items()}
        self.talkers = TalkerWatch(watched)
        self.on_reject, self.on_alarm = on_reject, on_alarm
        self._ready: deque[can.Message] = deque()

    # -- sending -----------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` signed, with the sync and tag frames due around it."""
        if self.signer is None:
            self.bus.send(msg, timeout)
            return
        for m in self.signer.outgoing(msg):
            self.bus.send(m, timeout)

    # -- receiving ---------------------------------------------------------------------------
    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame the node may handle, within ``timeout`` s (None: wait for one)."""
        if self._ready:
            return self._ready.popleft()
        end = None if timeout is None else time.monotonic() + timeout
        left = timeout
        refused = 0
        while True:
            msg = self.bus.recv(left)
            if msg is None:
                return None
            out = self._check(msg)
            if out:
                self._ready.extend(out[1:])
                return out[0]
            refused += 1
            if end is not None:  # frames that give nothing must not hold the caller past it
                left = end - time.monotonic()
                if left <= 0.0 and (timeout or refused >= MAX_REFUSED_PER_CALL):
                    return None
                left = max(0.0, left)  # 0: what is queued (bounded), then None

    def _check(self, msg: can.Message) -> list[can.Message]:
        fid = msg.arbitration_id
        ref = self._e2e.get(fid)
        if ref is not None and not msg.is_extended_id:
            data = msg.data
            if len(data) == ref[0] and data[0] == e2e.e2e_crc(data, ref[1]) and \
                    self.talkers.feed(fid, data[1] & 0xF) and self.on_alarm is not None:
                self.on_alarm("second_talker", {"frame": self._names[fid],
                                                "episodes": self.talkers.found[fid]})
        if self.verifier is None:
            return [msg]
        out, reason = self.verifier.accept(msg)
        if reason is not None:
            if self.on_reject is not None and not out:
                self.on_reject(msg, reason)
            if reason in FORGED and self.on_alarm is not None:
                self.on_alarm("auth_reject", {"frame": self._name(fid), "reason": reason,
                                              "count": self.verifier.forged()})
        return out

    def _name(self, fid: int) -> str:
        f = None if self.verifier is None else self.verifier.ids.get(fid)
        return f.name if f is not None else f"{fid:#x}"

    # -- the rest is the wrapped bus's --------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Authentication counts and second-talker episodes, for the node's stats JSON."""
        return {
            "enabled": self.signer is not None,
            "signed": None if self.signer is None else dict(self.signer.counts),
            "verified": None if self.verifier is None else dict(self.verifier.counts),
            "second_talker": {self._names.get(i, f"{i:#x}"): n
                              for i, n in self.talkers.found.items()},
        }

    def shutdown(self) -> None:
        self.bus.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)
