"""Optional atheris (libFuzzer, coverage-guided) harness for ``bridge.logs.iter_frames``.

Run: ``.venv/bin/python tests/fuzz/atheris_readers.py -atheris_runs=20000 CORPUS_DIR`` (or through
``run_fuzz.py``, which fills a corpus from ``tests/fixtures/real-logs``). The first input byte
chooses the format, the rest is the file. Tolerant mode must raise nothing, strict mode only
``ValueError``; anything else, or a read of one input lasting over 10 s, is a crash.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import tempfile
from pathlib import Path
from typing import Any

import atheris

with atheris.instrument_imports():
    from bridge import logs

FORMATS = [".asc", ".blf", ".log", ".trc", ".csv", ".mcap"]
_DIR = Path(tempfile.mkdtemp(prefix="atheris-readers-"))


def _hang(signum: int, frame: Any) -> None:
    raise RuntimeError("reader hangs: no result after 10 s")


def seed_corpus(out: Path) -> int:
    """Write the real logs (and candump/csv/mcap copies of their frames) as corpus entries."""
    real = Path(__file__).resolve().parents[1] / "fixtures" / "real-logs"
    out.mkdir(parents=True, exist_ok=True)
    frames = []
    n = 0
    for p in sorted(real.iterdir()):
        if p.suffix in FORMATS:
            (out / p.name).write_bytes(bytes([FORMATS.index(p.suffix)]) + p.read_bytes())
            n += 1
            if p.suffix in (".asc", ".blf"):
                frames += logs.read_frames(p)[0]
    for ext in (".log", ".csv", ".mcap"):
        tmp = _DIR / f"seed{ext}"
        logs.write_frames(tmp, frames)
        (out / f"seed{ext}").write_bytes(bytes([FORMATS.index(ext)]) + tmp.read_bytes())
        n += 1
    return n


def one_input(buf: bytes) -> None:
    if not buf:
        return
    ext = FORMATS[buf[0] % len(FORMATS)]
    p = _DIR / f"case{ext}"
    p.write_bytes(buf[1:])
    signal.alarm(10)
    try:
        list(logs.iter_frames(p, tolerant=True))
        with contextlib.suppress(ValueError):
            list(logs.iter_frames(p))
    finally:
        signal.alarm(0)


def main() -> None:
    logging.disable(logging.CRITICAL)  # python-can logs every bad TRC line
    signal.signal(signal.SIGALRM, _hang)
    if os.environ.get("ATHERIS_SEED_CORPUS"):
        seed_corpus(Path(os.environ["ATHERIS_SEED_CORPUS"]))
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
