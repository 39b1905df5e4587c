"""The authenticated control plane: SecOC-style MACs on every frame that commands something.

Which frames carry what is the DBC's ``BenchAuth`` attribute (``dbc/suspension.dbc``):

=======  =====================================  ===========================================
kind     frames                                 where the MAC is
=======  =====================================  ===========================================
``mac``  ACT_*, CTRL_Status (8 B); CTRL_FD,     the frame's last bytes: 24 bits in an 8-byte
         PLANT_FD (64 B)                        frame (bytes 5..7), 64 bits in a 64-byte one
``tag``  POST_*, PLANT_Status, BENCH_Command,   no room in the frame: a 40-bit MAC in the
         IMU_X/Y/Z (8 B, every bit in use)      sender's next ``AUTH_*`` frame (Kind 0, tag)
``auth`` AUTH_CTRL, AUTH_PLANT, AUTH_RIG        tags and syncs (Kind 1): 40-bit MAC
=======  =====================================  ===========================================

MAC = the first bits of HMAC-SHA256(key, data ID (2 B) || session (8 B) || freshness (8 B) ||
the frame's bytes 1.. before the MAC); the E2E CRC (byte 0) is computed last, over the MAC too,
so every reader that checks E2E still reads an authenticated frame as valid. A tag's MAC covers
its own bytes 1..2 and each covered frame's ID, length and bytes.

Freshness (64 bits) = the sender's *epoch* (32 bits: seconds since 2025-01-01 UTC of its wall
clock) and a per-frame count (32 bits) that restarts at 0 in every epoch. A frame carries only
the count's low 4 bits, and those are its E2E ``Counter``: no extra bits. The sender moves to a
new epoch at its first frame in each new second and announces it first in a sync frame (Kind 1:
the epoch's low 8 bits, the receiver takes the full value nearest its own clock; ``Covered`` 0),
repeated every 100 ms (``Covered`` 1). A receiver that adopts an epoch from a repeat (it started,
or lost the first sync, in the middle of that second) does not know how far each count went: it
finds the first frame of each ID among the next :data:`JOIN_STEPS` counts with its Counter, and
refuses what does not match as ``unsynced``, not as forged (so a late joiner may take, once per
ID, a frame recorded earlier in that second). The receiver accepts a sync only for a newer
epoch within :data:`MAX_SKEW_S` (2 s) of its own clock (so the hosts' clocks must agree that
well: one host, or NTP), and a frame only with the smallest count above the last one accepted
whose low bits are its Counter (up to 15 frames lost in a row; more costs the ID its frames
until the next epoch, at most 1 s). So a frame replayed from an older epoch (another run, even
with the same key and session, or seconds earlier in this one), a run with another key or
session, or a frame already seen fails; and a restarted sender, whose epoch is newer, is
admitted again at its first sync (within 1 s) without restarting the receiver.

Strength: a guess passes with probability 2^-24 (8-byte ``mac`` frames), 2^-40 (tags, syncs),
2^-64 (FD). A flood of forgeries at the 8,000 frames/s a classic 1 Mbit/s bus carries finds one
24-bit MAC in 35 minutes on average; every failed one is counted and reported
(:class:`AuthVerifier`), and a lucky one costs its ID the genuine frames until the next epoch
(the plant falls back to zero force).

Hand-written framing and freshness rules (AUTOSAR SecOC's, fitted to the DBC's free bits); the
crypto is the standard library's (:mod:`hashlib` SHA-256 in the RFC 2104 HMAC construction,
:class:`bridge.authkey.Hmac`, checked against :func:`hmac.digest` by the tests).
"""

from __future__ import annotations

import hmac
import itertools
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass

import can

from bridge import e2e
from bridge.authkey import AuthKey, Hmac
from bridge.dbc import MessageSpec, load_specs

EPOCH0 = 1_735_689_600  # 2025-01-01T00:00:00Z, s
SYNC_EVERY_S = 0.1
#: A sync is fresh only when its epoch is this close to the receiver's clock, s.
MAX_SKEW_S = 2
MAX_HELD = 8  # tagged frames held per sender before the oldest is dropped (a flood)
#: Counts with a frame's Counter a receiver that joined in mid-epoch tries (16 apart: 2048 frames
#: of one ID, a second of a 2 kHz loop): one frame's guess passes with 128 times the odds then.
JOIN_STEPS = 128


@dataclass(frozen=True)
class _Frame:
    """Authentication facts of one frame ID."""

    name: str
    frame_id: int
    kind: str  # mac | tag | auth
    sender: str
    auth_id: int  # the sender's AUTH_* frame ID
    data_id: bytes  # 2 bytes, big-endian
    state: int  # E2E CRC start state
    length: int
    mac_len: int  # bytes of MAC (mac: in the frame; auth: 5)
    group: int  # tag: frames sent back to back under one tag


class AuthPlan:
    """Every authenticated frame of one bus profile, from the DBC (``fd``: the CAN FD one)."""

    def __init__(self, fd: bool = False, specs: Mapping[str, MessageSpec] | None = None) -> None:
        specs = load_specs(fd=fd) if specs is None else specs
        auth_of = {s.senders[0]: s.frame_id for s in specs.values() if s.bench_auth == "auth"}
        fast_tagged: dict[str, int] = {}
        for s in specs.values():
            if s.bench_auth == "tag" and (s.cycle_time_s or 1.0) <= 0.01:
                fast_tagged[s.senders[0]] = fast_tagged.get(s.senders[0], 0) + 1
        self.by_id: dict[int, _Frame] = {}
        for s in specs.values():
            if s.bench_auth == "none" or s.is_extended_id:
                continue
            sender = s.senders[0]
            if sender not in auth_of:
                raise ValueError(f"DBC message {s.name}: BenchAuth {s.bench_auth} but no AUTH_* "
                                 f"frame of its sender {sender}")
            mac_len = {"mac": 3 if s.length <= 8 else 8, "auth": 5, "tag": 0}[s.bench_auth]
            if s.bench_auth == "mac":
                used = max(sig.start + sig.length for sig in s.message.signals)
                if used > 8 * (s.length - mac_len):
                    raise ValueError(f"DBC message {s.name}: signals reach bit {used}; BenchAuth "
                                     f"mac needs bytes {s.length - mac_len}.. free")
            group = fast_tagged.get(sender, 1) if (s.cycle_time_s or 1.0) <= 0.01 else 1
            self.by_id[s.frame_id] = _Frame(
                s.name, s.frame_id, s.bench_auth, sender, auth_of[sender],
                s.data_id.to_bytes(2, "big"), e2e.data_id_state(s.data_id), s.length, mac_len,
                group if s.bench_auth == "tag" else 1)

    def sent_by(self, node: str) -> list[_Frame]:
        return [f for f in self.by_id.values() if f.sender == node]


def _next_fv(last: int, nibble: int) -> int:
    """The smallest freshness value above ``last`` whose low 4 bits are ``nibble``."""
    return last + 1 + ((nibble - last - 1) & 0xF)


def _seal(data: bytearray, f: _Frame) -> None:
    data[0] = e2e.e2e_crc(data, f.state)


class AuthSigner:
    """Sender side of ``node``: :meth:`outgoing` turns one frame into the frames to send."""

    def __init__(self, key: AuthKey, plan: AuthPlan, node: str,
                 clock: Callable[[], float] = time.time) -> None:
        self.k, self.plan, self.node, self.clock = key, plan, node, clock
        self._mac = Hmac(key.key)
        mine = plan.sent_by(node)
        self.ids = {f.frame_id: f for f in mine if f.kind != "auth"}
        self.auth = next((f for f in mine if f.kind == "auth"), None)
        self.epoch = -1
        self._last: dict[int, int] = {}  # full freshness per frame ID in this epoch
        self._held: list[can.Message] = []  # tagged frames sent, tag not yet
        self._auth_counter = 0
        self._t_sync = -1.0
        self.counts = {"signed": 0, "tags": 0, "syncs": 0}

    def outgoing(self, msg: can.Message) -> list[can.Message]:
        """``msg`` authenticated, preceded by a sync or tag when due and followed by its tag
        when its group is complete. Frames this node does not authenticate pass as they are."""
        f = self.ids.get(msg.arbitration_id)
        if f is None or msg.is_extended_id or self.auth is None:
            return [msg]
        out: list[can.Message] = []
        now = self.clock()
        epoch = int(now) - EPOCH0
        # a group in progress (IMU_X held, IMU_Y due) ends in its epoch: cut at a new epoch,
        # its last frames would wait for the next group's tag (under lockstep: for ever)
        if epoch > self.epoch and not self._held:
            self.epoch = epoch
            self._last.clear()
            self._sync(out, now, repeat=False)
        elif now - self._t_sync >= SYNC_EVERY_S:
            self._sync(out, now, repeat=True)
        if f.kind == "mac":
            self._flush(out)
            data = msg.data
            if not isinstance(data, bytearray):
                data = msg.data = bytearray(data)
            fv = self._fv(f.frame_id, data[1] & 0xF)
            n = f.length - f.mac_len
            data[n:] = self._mac((f.data_id, self.k.session, fv.to_bytes(8, "big"),
                                         bytes(data[1:n])), f.mac_len)
            _seal(data, f)
            out.append(msg)
        else:  # tag: the frame now, its MAC in the tag after the group
            out.append(msg)
            self._held.append(msg)
            if len(self._held) >= f.group:
                self._flush(out)
        self.counts["signed"] += 1
        return out

    def _fv(self, frame_id: int, nibble: int) -> int:
        fv = _next_fv(self._last.get(frame_id, (self.epoch << 32) - 1), nibble)
        self._last[frame_id] = fv
        return fv

    def _auth_frame(self, kind: int, covered: int, epoch_low: int) -> bytearray:
        data = bytearray(8)
        data[1] = self._auth_counter | kind << 4 | covered << 5
        data[2] = epoch_low
        self._auth_counter = (self._auth_counter + 1) & 0xF
        return data

    def _send_auth(self, out: list[can.Message], data: bytearray) -> None:
        assert self.auth is not None
        _seal(data, self.auth)
        out.append(can.Message(timestamp=self.clock(), arbitration_id=self.auth.frame_id,
                               is_extended_id=False, data=data, check=False))

    def _sync(self, out: list[can.Message], now: float, repeat: bool) -> None:
        assert self.auth is not None
        data = self._auth_frame(1, int(repeat), self.epoch & 0xFF)
        data[3:] = self._mac((self.auth.data_id, self.k.session, b"sync",
                                     self.epoch.to_bytes(8, "big"), bytes(data[1:3])), 5)
        self._send_auth(out, data)
        self._t_sync = now
        self.counts["syncs"] += 1

    def _flush(self, out: list[can.Message]) -> None:
        """The tag of the held frames, if any."""
        if not self._held or self.auth is None:
            return
        held, self._held = self._held, []
        data = self._auth_frame(0, len(held), 0)
        fv = self._fv(self.auth.frame_id, data[1] & 0xF)
        data[3:] = self._mac((self.auth.data_id, self.k.session, fv.to_bytes(8, "big"),
                                     bytes(data[1:3]), *_covered(held)), 5)
        self._send_auth(out, data)
        self.counts["tags"] += 1

    def flush(self) -> list[can.Message]:
        """The pending tag (a group cut short), to send now."""
        out: list[can.Message] = []
        self._flush(out)
        return out


_NEAR = (-16, 16, -32, 32, -48, 48)  # counts tried when the expected one fails a tag's MAC


def _groups(held: list[can.Message], n: int) -> Iterator[list[can.Message]]:
    """Every other choice of ``n`` of the ``held`` frames, in order, the latest first (the
    last ``n`` were tried already): a forged frame between a group's frames is left out."""
    for idx in reversed(list(itertools.combinations(range(len(held)), n))[:-1]):
        yield [held[i] for i in idx]


def _covered(frames: Iterable[can.Message]) -> list[bytes]:
    return [m.arbitration_id.to_bytes(2, "big") + bytes((len(m.data),)) + bytes(m.data)
            for m in frames]


#: Reasons a frame is refused; the first four are what a forger, a replay or a second sender
#: causes (``stale``: a genuine sync replayed more than :data:`MAX_SKEW_S` late).
FORGED = ("mac", "untagged", "sync_mac", "stale")
REASONS = (*FORGED, "stale", "unsynced", "incomplete")


class AuthVerifier:
    """Receiver side of ``node``: :meth:`accept` says which frames may be handled now."""

    def __init__(self, key: AuthKey, plan: AuthPlan, node: str,
                 clock: Callable[[], float] = time.time) -> None:
        self.k, self.plan, self.node, self.clock = key, plan, node, clock
        self._mac = Hmac(key.key)
        self.ids = {i: f for i, f in plan.by_id.items() if f.sender != node}
        self.epoch: dict[int, int] = {}  # per sender AUTH_* ID
        self.last: dict[int, int] = {}  # full freshness per frame ID
        self.held: dict[int, deque[can.Message]] = {}
        self.joining: set[int] = set()  # IDs whose count is unknown in this epoch (a late join)
        # AUTH_* frames since the last verified tag: tags this node cannot check (it does not
        # receive what they cover: the rig and the IMU) still move the sender's count
        self.between: dict[int, int] = {}
        self.counts = {"ok": 0, **dict.fromkeys(REASONS, 0)}

    def accept(self, msg: can.Message) -> tuple[list[can.Message], str | None]:
        """``(frames to handle now, reason)``. A frame of an unauthenticated ID, or one that
        fails E2E (left to the node's E2E check), passes as it is with reason None; a tagged
        frame is held (``[]``, None) until its tag; a refused frame gives ``[]`` and its
        reason (:data:`REASONS`)."""
        f = self.ids.get(msg.arbitration_id)
        data = msg.data
        if f is None or msg.is_extended_id or len(data) != f.length or \
                data[0] != e2e.e2e_crc(data, f.state):
            return [msg], None
        epoch = self.epoch.get(f.auth_id)
        if f.kind == "tag":
            q = self.held.setdefault(f.auth_id, deque())
            q.append(msg)
            if len(q) > MAX_HELD:
                q.popleft()
                return self._no("untagged")
            return [], None
        if f.kind == "auth":
            return self._auth(msg, f, epoch)
        if epoch is None:
            return self._no("unsynced")
        fv = _next_fv(self.last.get(f.frame_id, (epoch << 32) - 1), data[1] & 0xF)
        n = f.length - f.mac_len
        body, want = bytes(data[1:n]), bytes(data[n:])
        mac = self._mac((f.data_id, self.k.session, fv.to_bytes(8, "big"), body), f.mac_len)
        if not hmac.compare_digest(mac, want):
            if f.frame_id not in self.joining:
                return self._no("mac")
            found = self._join(fv, lambda v: self._mac(
                (f.data_id, self.k.session, v.to_bytes(8, "big"), body), f.mac_len), want)
            if found is None:
                return self._no("unsynced")
            fv = found
        self.joining.discard(f.frame_id)
        self.last[f.frame_id] = fv
        self.counts["ok"] += 1
        return [msg], None

    @staticmethod
    def _join(fv: int, mac_of: Callable[[int], bytes], want: bytes) -> int | None:
        """The count after ``fv`` (same low 4 bits) whose MAC is ``want``, if any."""
        for step in range(1, JOIN_STEPS):
            v = fv + 16 * step
            if hmac.compare_digest(mac_of(v), want):
                return v
        return None

    def _no(self, reason: str) -> tuple[list[can.Message], str]:
        self.counts[reason] += 1
        return [], reason

    def _auth(self, msg: can.Message, f: _Frame,
              epoch: int | None) -> tuple[list[can.Message], str | None]:
        data = bytes(msg.data)
        kind, covered = (data[1] >> 4) & 1, data[1] >> 5
        if kind == 1:  # sync
            now = int(self.clock()) - EPOCH0
            full = now + (((data[2] - now) + 128) & 0xFF) - 128  # nearest value to now
            mac = self._mac((f.data_id, self.k.session, b"sync", full.to_bytes(8, "big"),
                                    data[1:3]), 5)
            if not hmac.compare_digest(mac, data[3:]):
                return self._no("sync_mac")
            if abs(full - now) > MAX_SKEW_S:  # a genuine sync replayed later: stale
                return self._no("stale")
            if epoch is None or full > epoch:
                self.between[f.frame_id] = 0
                self.epoch[f.auth_id] = full
                start = (full << 32) - 1
                ids = [i for i, g in self.ids.items() if g.auth_id == f.auth_id]
                for i in ids:
                    self.last[i] = start
                if covered:  # a repeat sync: this epoch's counts went on without us
                    self.joining.update(ids)
                else:
                    self.joining.difference_update(ids)
            else:
                self.between[f.frame_id] = self.between.get(f.frame_id, 0) + 1
            self.counts["ok"] += 1
            return [msg], None
        q = self.held.get(f.auth_id) or deque()
        frames = list(q)
        q.clear()
        if epoch is None:
            return self._no("unsynced")
        if len(frames) < covered or covered == 0:
            self.between[f.frame_id] = self.between.get(f.frame_id, 0) + 1
            return self._no("incomplete")
        last = self.last.get(f.frame_id, (epoch << 32) - 1)
        fv = _next_fv(last + self.between.get(f.frame_id, 0), data[1] & 0xF)
        held, want = frames, data[3:]

        def mac_of(v: int, group: list[can.Message]) -> bytes:
            return self._mac((f.data_id, self.k.session, v.to_bytes(8, "big"), data[1:3],
                              *_covered(group)), 5)

        frames = held[len(held) - covered:]  # the sender's group: the last frames held
        if not hmac.compare_digest(mac_of(fv, frames), want):
            found = None
            if f.frame_id in self.joining:
                found = self._join(fv, lambda v: mac_of(v, frames), want)
            else:  # unchecked tags counted wrong (lost, or forged ones among them)
                found = next((v for v in (fv + d for d in _NEAR) if v > last
                              and hmac.compare_digest(mac_of(v, frames), want)), None)
            if found is None:  # another sender's frames among the group's: find the group
                frames = next((g for g in _groups(held, covered)
                               if hmac.compare_digest(mac_of(fv, g), want)), [])
                if not frames:
                    return self._no("unsynced" if f.frame_id in self.joining else "mac")
            else:
                fv = found
        self.joining.discard(f.frame_id)
        self.last[f.frame_id] = fv
        self.between[f.frame_id] = 0
        self.counts["ok"] += 1
        extra = len(held) - covered
        if extra:  # frames nobody vouched for came with the group: another sender's
            self.counts["untagged"] += extra
        return [*frames, msg], ("untagged" if extra else None)

    def forged(self) -> int:
        """Frames refused for a wrong MAC or held without a tag (a forger or a second
        sender; a frame lost under a tag counts as ``incomplete`` instead)."""
        return sum(self.counts[r] for r in FORGED)

