"""The run's authentication key: a key (>= 16 bytes) and a session value, from a file or the
environment a ``bench run`` hands its nodes, and its MAC function (:mod:`bridge.auth` uses
both)."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from bridge.secoc import MIN_KEY_BYTES, check_key

ENV_KEY = "SUSPENSION_BENCH_AUTH_KEY"
ENV_SESSION = "SUSPENSION_BENCH_AUTH_SESSION"


@dataclass(frozen=True)
class AuthKey:
    """The run's key (>= 16 bytes) and session value (8 bytes), both secret to the bench."""

    key: bytes
    session: bytes = bytes(8)

    def __post_init__(self) -> None:
        check_key(self.key)
        if len(self.session) != 8:
            raise ValueError(f"auth session is {len(self.session)} bytes: expected 8")

    @classmethod
    def generate(cls) -> AuthKey:
        """A fresh random key and session (one per ``bench run``)."""
        return cls(os.urandom(32), os.urandom(8))

    def environ(self) -> dict[str, str]:
        """The environment variables that hand this key to a child node."""
        return {ENV_KEY: self.key.hex(), ENV_SESSION: self.session.hex()}


def _hex(text: str, what: str) -> bytes:
    try:
        return bytes.fromhex("".join(text.split()))
    except ValueError:
        raise ValueError(f"{what} is not hex (expected e.g. {2 * MIN_KEY_BYTES} hex digits)"
                         ) from None


def load_auth_key(key_file: str | Path | None = None,
                  environ: Mapping[str, str] | None = None) -> AuthKey | None:
    """The key from ``key_file`` (hex text) or else :data:`ENV_KEY`; None when neither is
    given. The session from :data:`ENV_SESSION` (hex, 8 bytes), else zero. ``ValueError`` /
    ``FileNotFoundError`` name what is wrong; the key itself is never printed."""
    env = os.environ if environ is None else environ
    if key_file is not None:
        p = Path(key_file)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such key file")
        where = str(p)
        text = p.read_text(encoding="ascii", errors="replace")
    else:
        text = env.get(ENV_KEY, "")
        where = f"${ENV_KEY}"
        if not text.strip():
            return None
    key = _hex(text, f"key from {where}")
    session = _hex(env.get(ENV_SESSION, "") or "00" * 8, f"${ENV_SESSION}")
    try:
        return AuthKey(key, session)
    except ValueError as exc:
        raise ValueError(f"{exc} (from {where})") from None


class Hmac:
    """HMAC-SHA256 of one key with the padded key's hash states made once (RFC 2104): 0.9 us
    a MAC here against 6.5 us for :func:`hmac.digest`, which sets up OpenSSL every call."""

    def __init__(self, key: bytes) -> None:
        k = hashlib.sha256(key).digest() if len(key) > 64 else key
        k = k.ljust(64, b"\0")
        self._inner = hashlib.sha256(bytes(b ^ 0x36 for b in k))
        self._outer = hashlib.sha256(bytes(b ^ 0x5C for b in k))

    def __call__(self, parts: Iterable[bytes], n: int) -> bytes:
        """The first ``n`` bytes of the MAC of the concatenated ``parts``."""
        h = self._inner.copy()
        h.update(b"".join(parts))
        o = self._outer.copy()
        o.update(h.digest())
        return o.digest()[:n]
