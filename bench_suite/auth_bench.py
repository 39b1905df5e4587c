"""Cost of the authenticated control plane per frame (:mod:`bridge.auth`).

``python -m bench_suite auth`` writes ``bench/results/auth.json``: the best per-frame time (us)
of signing and of verifying an ACT_* frame (24-bit MAC in the frame), a CTRL_FD frame (64-bit
MAC) and a group of four POST_* frames with its tag, on top of the encoder's own time; and of
refusing a forged ACT_* frame (valid CRC, wrong MAC) and a flood frame with a bad CRC (dropped
by the CRC check before any MAC is computed).
"""

from __future__ import annotations

import json
import time
import timeit
from collections.abc import Callable
from typing import Any

import can

from bridge.auth import EPOCH0, AuthPlan, AuthSigner, AuthVerifier
from bridge.authkey import AuthKey
from bridge.codec import Codec
from bridge.fastenc import FastEncoder

REPEATS = 200  # the minimum over many short runs: a loaded host's noise only adds
N = 200


class _Clock:
    t = EPOCH0 + 100.0

    def __call__(self) -> float:
        return self.t


def _best_us(fn: Callable[[], object], n: int) -> float:
    """Microseconds per item of the fastest of REPEATS calls of ``fn`` (``n`` items each)."""
    return min(timeit.repeat(fn, number=1, repeat=REPEATS)) / n * 1e6


def _case(fd: bool, name: str, signals: dict[str, float]) -> dict[str, float]:
    key, clock = AuthKey.generate(), _Clock()
    plan = AuthPlan(fd)
    codec = Codec(node="CONTROLLER", fd=fd)
    enc = FastEncoder(codec, name)
    signer = AuthSigner(key, plan, "CONTROLLER", clock)
    verifier = AuthVerifier(key, plan, "PLANT", clock)
    for m in signer.outgoing(enc.encode(signals)):  # the sync
        verifier.accept(m)
    frames: list[can.Message] = []

    def encode_only() -> None:
        for _ in range(N):
            enc.encode(signals)

    def sign() -> None:
        frames.clear()
        for _ in range(N):
            frames.extend(signer.outgoing(enc.encode(signals)))

    def verify() -> None:
        for m in frames:
            verifier.accept(m)

    t_enc = t_sign = t_verify = float("inf")
    for _ in range(REPEATS):  # alternate, and verify the frames just signed, in order
        t_enc = min(t_enc, _best_once(encode_only) / N * 1e6)
        t_sign = min(t_sign, _best_once(sign) / N * 1e6)
        t_verify = min(t_verify, _best_once(verify) / N * 1e6)
    assert verifier.counts["mac"] == 0, verifier.counts
    return {"encode_us": t_enc, "sign_us": t_sign - t_enc, "verify_us": t_verify}


def _best_once(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def run() -> dict[str, Any]:
    act = _case(False, "ACT_FL", {"ReplySeq": 1, "Force": 1234.5, "Mode": 1})
    fd_sig = {"ReplySeq": 1.0}
    for c in ("FL", "FR", "RL", "RR"):
        fd_sig.update({f"Force_{c}": 100.0, f"Mode_{c}": 1, f"Disp_{c}": 0.0, f"Vel_{c}": 0.0})
    fd = _case(True, "CTRL_FD", fd_sig)
    post = _case(False, "POST_FL", {"ReplySeq": 1, "Disp": 0.001, "Vel": 0.01})
    key, clock = AuthKey.generate(), _Clock()
    verifier = AuthVerifier(key, AuthPlan(), "PLANT", clock)
    signer = AuthSigner(key, AuthPlan(), "CONTROLLER", clock)
    enc = FastEncoder(Codec(node="CONTROLLER"), "ACT_FL")
    for m in signer.outgoing(enc.encode({"ReplySeq": 1, "Force": 0.0, "Mode": 1})):
        verifier.accept(m)
    forged = enc.encode({"ReplySeq": 1, "Force": 5000.0, "Mode": 1})
    bad_crc = can.Message(arbitration_id=0x10, data=bytes(8), is_extended_id=False)

    def refuse() -> None:
        for _ in range(N):
            verifier.accept(forged)

    def drop() -> None:
        for _ in range(N):
            verifier.accept(bad_crc)

    return {"act_8byte_mac24": act, "ctrl_fd_mac64": fd,
            "post_tagged_per_frame": post,  # the tag's cost spread over its 4 frames
            "refuse_forged_act_us": _best_us(refuse, N),
            "pass_bad_crc_us": _best_us(drop, N)}


if __name__ == "__main__":
    from bench_suite import write_result

    result = run()
    print(json.dumps(result, indent=2))
    print(f"-> {write_result('auth', result)}")
