"""Optional atheris (libFuzzer, coverage-guided) harness for ``bridge.codec.Codec.decode``.

Run: ``.venv/bin/python tests/fuzz/atheris_decoder.py -atheris_runs=100000`` (or through
``run_fuzz.py --atheris``). The first input bytes choose the profile, ID and flags, the rest is
the payload; any exception escaping ``decode`` (or its inner ``_decode``) is a crash.
"""

from __future__ import annotations

import sys

import atheris

with atheris.instrument_imports():
    import can

    from bridge.codec import Codec, Verdict

CODECS = [Codec(fd=False), Codec(fd=True)]
IDS = [sorted(s.frame_id for s in c.specs.values()) for c in CODECS]


def one_input(buf: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(buf)
    profile = fdp.ConsumeIntInRange(0, 1)
    flags = fdp.ConsumeIntInRange(0, 31)
    ids = IDS[profile]
    pick = fdp.ConsumeIntInRange(0, len(ids))
    arb = ids[pick] if pick < len(ids) else fdp.ConsumeIntInRange(0, 0x1FFFFFFF)
    data = fdp.ConsumeBytes(64 if flags & 1 else 8)
    msg = can.Message(arbitration_id=arb, is_extended_id=bool(flags & 2) or arb > 0x7FF,
                      is_fd=bool(flags & 1), is_remote_frame=bool(flags & 4),
                      is_error_frame=bool(flags & 8), data=data, check=False)
    codec = CODECS[profile]
    inner = codec._decode(msg)  # must not raise on a well-formed Message
    out = codec.decode(msg)
    if not isinstance(out.verdict, Verdict) or not isinstance(inner.verdict, Verdict):
        raise AssertionError(f"verdict {out.verdict!r}")


def main() -> None:
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
