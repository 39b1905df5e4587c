"""Authenticated frames, SecOC style: a truncated HMAC-SHA256 and a truncated freshness value.

Layout of a protected frame of ``frame_len`` bytes (the last ``fv_bytes + mac_bytes`` reserved)::

    [ application bytes, zero-padded to app_len ][ freshness, low fv_bits, big-endian ][ MAC ]

The MAC is the first ``mac_bits`` of HMAC-SHA256(key, data_id (2 bytes BE) || application bytes
|| full 64-bit freshness (BE)), as in AUTOSAR SecOC (Data ID, Authentic PDU, Freshness Value).
Sender and receiver each keep the full 64-bit freshness counter; the frame carries only its low
bits. The receiver rebuilds the full value from its last accepted one (AUTOSAR's rule: same upper
bits if the received low bits are larger, else upper bits + 1) and accepts only a value that is
greater than the last accepted one and at most ``window`` ahead of it, and whose MAC matches.
A replay of the last frame, an older frame, a frame with a wrong key or a random MAC is rejected.

Byte budget (``PROFILES``):

================  =========  ====  =====  ======  =================================================
profile           frame      FV    MAC    app     use
================  =========  ====  =====  ======  =================================================
``classic-act``   8 bytes    8 b   16 b   5 B     ACT_* (37 bits used): 2^-16 per forgery attempt
``classic``       8 bytes    8 b   24 b   4 B     4-byte payloads: 2^-24 per attempt
``fd``            64 bytes   32 b  128 b  44 B    CTRL_FD (27 B used): full security margin
================  =========  ====  =====  ======  =================================================

A 16-bit MAC is guessed once in 65,536 tries: at 500 forged frames/s that is about one accepted
forgery every 2 minutes, so classic frames only raise the bar; use the ``fd`` profile (CAN FD) for
a real security margin. The crypto is the standard library's (:mod:`hmac`, :mod:`hashlib`); only
the framing and freshness rules are written here.
"""

from __future__ import annotations

import hashlib
import hmac
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import can

ENV_KEY = "SUSPENSION_BENCH_SECOC_KEY"
MIN_KEY_BYTES = 16
_FRAME_LENGTHS = (1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@dataclass(frozen=True)
class SecOcProfile:
    """Frame length in bytes, freshness bits carried, MAC bits carried (multiples of 8)."""

    frame_len: int = 8
    fv_bits: int = 8
    mac_bits: int = 24

    def __post_init__(self) -> None:
        if self.frame_len not in _FRAME_LENGTHS:
            raise ValueError(f"SecOC frame_len {self.frame_len}: expected one of {_FRAME_LENGTHS}")
        if self.fv_bits % 8 or not 8 <= self.fv_bits <= 64:
            raise ValueError(f"SecOC fv_bits {self.fv_bits}: expected a multiple of 8 in 8..64")
        if self.mac_bits % 8 or not 16 <= self.mac_bits <= 256:
            raise ValueError(f"SecOC mac_bits {self.mac_bits}: expected a multiple of 8 in 16..256")
        if self.app_len < 0:
            raise ValueError(f"SecOC profile {self}: freshness and MAC do not fit in the frame")

    @property
    def fv_bytes(self) -> int:
        return self.fv_bits // 8

    @property
    def mac_bytes(self) -> int:
        return self.mac_bits // 8

    @property
    def app_len(self) -> int:
        """Application bytes left in the frame."""
        return self.frame_len - self.fv_bytes - self.mac_bytes


PROFILES: dict[str, SecOcProfile] = {
    "classic-act": SecOcProfile(8, 8, 16),
    "classic": SecOcProfile(8, 8, 24),
    "fd": SecOcProfile(64, 32, 128),
}


def check_key(key: bytes) -> bytes:
    """``key`` as bytes; ``ValueError`` if shorter than :data:`MIN_KEY_BYTES`."""
    key = bytes(key)
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(
            f"SecOC key is {len(key)} bytes: expected at least {MIN_KEY_BYTES} bytes "
            f"({2 * MIN_KEY_BYTES} hex digits)"
        )
    return key


def _hex_key(text: str, where: str) -> bytes:
    digits = "".join(text.split())
    try:
        key = bytes.fromhex(digits)
    except ValueError:
        raise ValueError(f"SecOC key from {where} is not hex (expected e.g. 32 hex digits)"
                         ) from None
    try:
        return check_key(key)
    except ValueError as exc:
        raise ValueError(f"{exc} (from {where})") from None


def load_key(key_file: str | Path | None = None, environ: Mapping[str, str] | None = None
             ) -> bytes:
    """The SecOC key from ``key_file`` (hex text) or else the environment variable
    :data:`ENV_KEY` (hex). ``FileNotFoundError``/``ValueError`` say what is missing or wrong;
    the key itself is never printed."""
    if key_file is not None:
        p = Path(key_file)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such SecOC key file")
        return _hex_key(p.read_text(encoding="ascii", errors="replace"), str(p))
    env = os.environ if environ is None else environ
    text = env.get(ENV_KEY, "")
    if not text.strip():
        raise ValueError(f"no SecOC key: set {ENV_KEY} (hex, at least {2 * MIN_KEY_BYTES} "
                         f"digits) or pass --secoc-key-file")
    return _hex_key(text, f"${ENV_KEY}")


class _SecOcBase:
    def __init__(self, key: bytes, data_id: int, profile: SecOcProfile | str = "classic"
                 ) -> None:
        if not 0 <= data_id <= 0xFFFF:
            raise ValueError(f"SecOC data_id {data_id}: expected 0..0xFFFF")
        if isinstance(profile, str):
            if profile not in PROFILES:
                raise ValueError(f"SecOC profile {profile!r}: expected one of {sorted(PROFILES)}")
            profile = PROFILES[profile]
        self._key = check_key(key)
        self.data_id = data_id
        self.profile = profile

    def _mac(self, app: bytes, freshness: int) -> bytes:
        msg = self.data_id.to_bytes(2, "big") + app + freshness.to_bytes(8, "big")
        return hmac.new(self._key, msg, hashlib.sha256).digest()[: self.profile.mac_bytes]

    def _pad(self, payload: bytes) -> bytes:
        n = self.profile.app_len
        if len(payload) > n:
            raise ValueError(f"SecOC payload of {len(payload)} bytes: at most {n} fit in "
                             f"{self.profile}")
        return bytes(payload) + bytes(n - len(payload))


class SecOcSigner(_SecOcBase):
    """Protects payloads of one data ID. ``freshness`` is the last value used (start 0)."""

    def __init__(self, key: bytes, data_id: int, profile: SecOcProfile | str = "classic",
                 freshness: int = 0) -> None:
        super().__init__(key, data_id, profile)
        self.freshness = freshness

    def protect(self, payload: bytes, freshness: int) -> bytes:
        """The frame bytes (``profile.frame_len``) for ``payload`` at full ``freshness``."""
        if not 0 <= freshness < 1 << 64:
            raise ValueError(f"SecOC freshness {freshness}: expected 0..2**64-1")
        app = self._pad(payload)
        fv = (freshness & ((1 << self.profile.fv_bits) - 1)).to_bytes(self.profile.fv_bytes, "big")
        return app + fv + self._mac(app, freshness)

    def protect_next(self, payload: bytes) -> bytes:
        """:meth:`protect` with the next value of the signer's own counter."""
        self.freshness += 1
        return self.protect(payload, self.freshness)


class SecOcVerifier(_SecOcBase):
    """Checks frames of one data ID and keeps the last accepted full freshness (``last``).

    ``window``: how far ahead of ``last`` a frame may be (frames lost in between); default
    ``min(2**fv_bits - 1, 4096)``. ``counts`` tallies the verdicts.
    """

    def __init__(self, key: bytes, data_id: int, profile: SecOcProfile | str = "classic",
                 window: int | None = None, last: int = 0) -> None:
        super().__init__(key, data_id, profile)
        limit = (1 << self.profile.fv_bits) - 1
        self.window = min(limit, 4096) if window is None else window
        if not 1 <= self.window <= limit:
            raise ValueError(f"SecOC window {self.window}: expected 1..{limit} "
                             f"(2**fv_bits - 1) so the freshness rebuild is unambiguous")
        self.last = last
        self.counts: dict[str, int] = {"ok": 0, "length": 0, "freshness": 0, "mac": 0}

    def resync(self, freshness: int) -> None:
        """Set the last accepted freshness from a trusted source (e.g. at session start)."""
        self.last = freshness

    def reconstruct(self, truncated: int) -> int:
        """The full freshness value that low bits ``truncated`` stand for, given ``last``."""
        bits = self.profile.fv_bits
        if bits == 64:
            return truncated
        mod = 1 << bits
        high, low = self.last & ~(mod - 1), self.last & (mod - 1)
        return (high | truncated) if truncated > low else ((high + mod) | truncated)

    def verify(self, frame_payload: bytes) -> tuple[bool, bytes, str]:
        """``(ok, application bytes, reason)``; reason ``"ok"``, ``"length"`` (wrong frame
        length), ``"freshness"`` (not newer than the last accepted or beyond the window: a
        replay) or ``"mac"`` (wrong MAC: forged, wrong key, or replayed with another freshness).
        Only an accepted frame advances ``last``."""
        prof = self.profile
        data = bytes(frame_payload)
        if len(data) != prof.frame_len:
            return self._verdict("length", b"")
        app = data[: prof.app_len]
        truncated = int.from_bytes(data[prof.app_len : prof.app_len + prof.fv_bytes], "big")
        mac = data[prof.app_len + prof.fv_bytes :]
        full = self.reconstruct(truncated)
        if not 0 < full - self.last <= self.window:
            return self._verdict("freshness", b"")
        if not hmac.compare_digest(mac, self._mac(app, full)):
            return self._verdict("mac", b"")
        self.last = full
        return self._verdict("ok", app)

    def _verdict(self, reason: str, app: bytes) -> tuple[bool, bytes, str]:
        self.counts[reason] += 1
        return reason == "ok", app, reason


def protect_message(msg: can.Message, signer: SecOcSigner, freshness: int | None = None
                    ) -> can.Message:
    """A copy of ``msg`` whose data is the protected frame (``freshness`` None: the signer's
    next value). Application bytes beyond ``app_len`` must be zero (unused signal space)."""
    app_len = signer.profile.app_len
    data = bytes(msg.data)
    if any(data[app_len:]):
        raise ValueError(f"frame {msg.arbitration_id:#x}: bytes {app_len}.. are in use; SecOC "
                         f"{signer.profile} leaves {app_len} application bytes")
    app = data[:app_len]
    out = signer.protect_next(app) if freshness is None else signer.protect(app, freshness)
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                       is_extended_id=msg.is_extended_id, channel=msg.channel, data=out,
                       is_fd=msg.is_fd or len(out) > 8, bitrate_switch=msg.bitrate_switch,
                       is_rx=msg.is_rx)


def verify_message(msg: can.Message, verifier: SecOcVerifier
                   ) -> tuple[bool, can.Message | None, str]:
    """``(ok, message with the freshness and MAC bytes zeroed, reason)``: the returned frame
    keeps its length so the DBC decodes it as before; ``None`` when rejected."""
    ok, app, reason = verifier.verify(bytes(msg.data))
    if not ok:
        return False, None, reason
    data = app + bytes(len(msg.data) - len(app))
    return True, can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                             is_extended_id=msg.is_extended_id, channel=msg.channel, data=data,
                             is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
                             is_rx=msg.is_rx), reason
