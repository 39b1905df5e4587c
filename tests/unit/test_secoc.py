"""bridge.secoc: legitimate frames pass; forged, replayed and wrong-key frames never do."""

from __future__ import annotations

import random
from pathlib import Path

import can
import pytest

from bridge.secoc import (
    ENV_KEY,
    PROFILES,
    SecOcProfile,
    SecOcSigner,
    SecOcVerifier,
    load_key,
    protect_message,
    verify_message,
)

KEY = bytes(range(16))
ATTEMPTS = 10_000


def pair(profile: str = "classic", data_id: int = 0x10) -> tuple[SecOcSigner, SecOcVerifier]:
    return SecOcSigner(KEY, data_id, profile), SecOcVerifier(KEY, data_id, profile)


def payload(rng: random.Random, profile: str) -> bytes:
    return rng.randbytes(PROFILES[profile].app_len)


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_legit_frames_accepted_in_order(profile: str) -> None:
    rng = random.Random(1)
    signer, verifier = pair(profile)
    for _ in range(ATTEMPTS):
        app = payload(rng, profile)
        frame = signer.protect_next(app)
        assert len(frame) == PROFILES[profile].frame_len
        assert verifier.verify(frame) == (True, app, "ok")
    assert verifier.last == ATTEMPTS and verifier.counts["ok"] == ATTEMPTS


@pytest.mark.parametrize("profile", ["classic", "fd"])
def test_random_macs_all_rejected(profile: str) -> None:
    rng = random.Random(2)
    signer, verifier = pair(profile)
    n_mac = PROFILES[profile].mac_bytes
    rejected = 0
    for _ in range(ATTEMPTS):
        good = signer.protect(payload(rng, profile), verifier.last + 1)
        forged = good[:-n_mac] + rng.randbytes(n_mac)
        if forged == good:
            continue
        ok, app, reason = verifier.verify(forged)
        rejected += (not ok) and reason == "mac" and app == b""
    assert rejected == ATTEMPTS
    assert verifier.last == 0  # nothing forged moved the counter


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_wrong_key_valid_layout_all_rejected(profile: str) -> None:
    rng = random.Random(3)
    _, verifier = pair(profile)
    rejected = 0
    for i in range(ATTEMPTS):
        rogue = SecOcSigner(rng.randbytes(16), 0x10, profile)
        frame = rogue.protect(payload(rng, profile), verifier.last + 1 + i % 50)
        ok, _, reason = verifier.verify(frame)
        rejected += (not ok) and reason == "mac"
    assert rejected == ATTEMPTS


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_replays_all_rejected(profile: str) -> None:
    rng = random.Random(4)
    signer, verifier = pair(profile)
    history: list[bytes] = []
    rejected = 0
    for _ in range(ATTEMPTS):
        frame = signer.protect_next(payload(rng, profile))
        assert verifier.verify(frame)[0]
        history.append(frame)
        old = history[-1] if rng.random() < 0.5 else rng.choice(history)
        ok, _, reason = verifier.verify(old)
        rejected += (not ok) and reason in ("freshness", "mac")
    assert rejected == ATTEMPTS


def test_random_frames_and_other_data_id_rejected() -> None:
    rng = random.Random(5)
    _, verifier = pair("classic")
    other = SecOcSigner(KEY, 0x11, "classic")  # same key, another frame's data ID
    for i in range(ATTEMPTS):
        assert not verifier.verify(rng.randbytes(8))[0]
        assert verifier.verify(other.protect(b"abcd", 1 + i % 200))[2] == "mac"
    assert verifier.verify(b"short")[2] == "length"


def test_freshness_resync_within_window_and_across_wrap() -> None:
    signer, verifier = pair("classic")  # 8-bit FV, window 255
    for f in (1, 101, 250, 260, 514):  # gaps 100, 149, 10 (over the wrap), 254
        ok, _, reason = verifier.verify(signer.protect(b"x", f))
        assert ok, (f, reason)
        assert verifier.last == f
    # the same low bits 256 later cannot be told from a replay: rejected
    assert verifier.verify(signer.protect(b"x", 514 + 256))[2] == "freshness"


def test_gap_beyond_window_rejected_until_resync() -> None:
    signer, verifier = pair("fd")  # 32-bit FV, window 4096
    assert verifier.verify(signer.protect(b"a", 1))[0]
    assert verifier.verify(signer.protect(b"a", 1 + 4096))[0]
    far = signer.protect(b"a", 4097 + 5000)
    assert verifier.verify(far)[2] == "freshness"
    verifier.resync(4097 + 4999)
    assert verifier.verify(far)[0]


def test_message_helpers_keep_the_dbc_length() -> None:
    signer, verifier = pair("classic-act", data_id=0x10)
    msg = can.Message(arbitration_id=0x10, is_extended_id=False, data=b"\x11\x22\x33\x44\x15\0\0\0")
    prot = protect_message(msg, signer)
    assert len(prot.data) == 8 and prot.data[:5] == msg.data[:5] and prot.data[5:] != b"\0\0\0"
    ok, out, reason = verify_message(prot, verifier)
    assert ok and reason == "ok" and out is not None and out.data == msg.data
    assert verify_message(prot, verifier) == (False, None, "freshness")
    with pytest.raises(ValueError, match=r"bytes 5\.\. are in use"):
        protect_message(can.Message(arbitration_id=0x10, data=bytes(7) + b"\1"), signer)


def test_key_from_env_and_file(tmp_path: Path) -> None:
    hexkey = KEY.hex()
    assert load_key(environ={ENV_KEY: hexkey}) == KEY
    f = tmp_path / "k.hex"
    f.write_text(hexkey[:16] + "\n" + hexkey[16:] + "\n")
    assert load_key(f, environ={}) == KEY
    with pytest.raises(ValueError, match=ENV_KEY):
        load_key(environ={})
    with pytest.raises(ValueError, match="at least 16 bytes"):
        load_key(environ={ENV_KEY: "abcd"})
    with pytest.raises(ValueError, match="not hex") as exc:
        load_key(environ={ENV_KEY: "zz" * 16})
    assert "zz" not in str(exc.value)  # the key text is never echoed
    with pytest.raises(FileNotFoundError, match="no such SecOC key file"):
        load_key(tmp_path / "missing")


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"frame_len": 9}, "frame_len"), ({"fv_bits": 4}, "fv_bits"), ({"mac_bits": 8}, "mac_bits"),
    ({"frame_len": 4, "fv_bits": 16, "mac_bits": 24}, "do not fit"),
])
def test_bad_profiles(kwargs: dict[str, int], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SecOcProfile(**kwargs)


def test_bad_verifier_and_signer_args() -> None:
    with pytest.raises(ValueError, match="window"):
        SecOcVerifier(KEY, 1, "classic", window=256)
    with pytest.raises(ValueError, match="data_id"):
        SecOcSigner(KEY, 0x10000)
    with pytest.raises(ValueError, match="at least 16"):
        SecOcSigner(b"short", 1)
    with pytest.raises(ValueError, match="at most 4"):
        SecOcSigner(KEY, 1).protect(b"12345", 1)
