"""Fuzz every log reader on random and mutated (bit-flipped, truncated, spliced) real logs.

Seeds: the real logs of ``tests/fixtures/real-logs`` plus candump ``.log``, ``.csv`` and
``.mcap`` files written from their frames. Two targets:

* ``bridge.logs.iter_frames`` (the project's wrapper): in tolerant mode nothing may escape; in
  strict mode only ``ValueError`` (its documented error). A violation fails the test.
* python-can's raw readers (ASC, BLF, candump, TRC): what escapes is recorded, not failed (they
  are not ours); the fuzz report lists the exception types per reader.
"""

from __future__ import annotations

import atexit
import logging
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import fuzzkit
import pytest
from can.io.asc import ASCReader
from can.io.blf import BLFReader
from can.io.canutils import CanutilsLogReader
from can.io.trc import TRCReader
from hypothesis import given
from hypothesis import strategies as st

REAL = Path(__file__).resolve().parents[1] / "fixtures" / "real-logs"
RAW = {".asc": ASCReader, ".blf": BLFReader, ".log": CanutilsLogReader, ".trc": TRCReader}
_WORK = Path(tempfile.mkdtemp(prefix="fuzz-readers-"))
atexit.register(shutil.rmtree, _WORK, ignore_errors=True)


def _seeds() -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for p in sorted(REAL.iterdir()):
        if p.suffix in RAW:
            out.setdefault(p.suffix, []).append(p.read_bytes())
    try:
        from bridge.logs import read_frames, write_frames
    except ImportError:
        return out
    frames = []
    for p in sorted(REAL.glob("*.asc")) + sorted(REAL.glob("*.blf")):
        frames += read_frames(p)[0]
    for ext in (".log", ".csv", ".mcap", ".asc.gz"):
        target = _WORK / f"seed{ext}"
        write_frames(target, frames)
        out.setdefault(ext, []).append(target.read_bytes())
    # candump's screen layout (-ta -x), which a .log may hold too
    out[".log"].append("".join(
        f" ({m.timestamp:.6f})  can0  {'RX' if m.is_rx else 'TX'} - -  "
        f"{m.arbitration_id:03X}   [{len(m.data)}] " + "".join(f" {b:02X}" for b in m.data) + "\n"
        for m in frames if not (m.is_fd or m.is_error_frame or m.is_remote_frame)
        and not m.is_extended_id and m.arbitration_id <= 0x7FF).encode())
    return out


SEEDS = _seeds()


@st.composite
def mutated(draw: Any, ext: str) -> bytes:
    """A seed of format ``ext`` after 1..4 mutations, or pure random bytes."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.binary(max_size=2048))
    data = bytearray(draw(st.sampled_from(SEEDS[ext])))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "truncate", "insert", "delete", "byte", "splice"]))
        n = len(data)
        at = draw(st.integers(0, max(n - 1, 0)))
        if op == "flip" and n:
            data[at] ^= 1 << draw(st.integers(0, 7))
        elif op == "truncate":
            del data[at:]
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del data[at : at + draw(st.integers(1, 64))]
        elif op == "byte" and n:
            data[at] = draw(st.sampled_from([0, 0xFF, 0x0A, 0x20, 0x2C, 0x7F, 0x80]))
        elif op == "splice":
            other = draw(st.sampled_from([s for v in SEEDS.values() for s in v]))
            data[at:] = other[draw(st.integers(0, len(other))) :]
    return bytes(data)


def _file(ext: str, data: bytes) -> Path:
    p = _WORK / f"case{ext}"
    p.write_bytes(data)
    return p


class HangError(BaseException):
    """A reader spent more than HANG_S on one small input (an endless loop).

    A ``BaseException``: python-can's BLF loop logs a warning each turn, and ``logging`` swallows
    any ``Exception`` raised inside a handler, so an ``Exception`` here was lost and the alarm
    never came again (the first campaign hung 14 minutes in the raw BLF harness). The alarm also
    re-arms itself each second until the error gets through.
    """


HANG_S = 10


def _alarm(signum: int, frame: Any) -> None:
    signal.alarm(1)
    raise HangError("no result within the hang limit")


def _drain(it: Iterator[Any], hang_s: int = HANG_S) -> int:
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(hang_s)
    try:
        return sum(1 for _ in it)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


WRAPPED = sorted(e for e in (".asc", ".blf", ".log", ".trc", ".csv", ".mcap", ".asc.gz")
                 if e in SEEDS)


@pytest.mark.parametrize("ext", WRAPPED)
def test_bridge_logs_lets_only_its_documented_error_escape(ext: str) -> None:
    logs = pytest.importorskip("bridge.logs", reason="bridge/logs.py is not there yet")
    harness = f"bridge.logs{ext}"

    @fuzzkit.FUZZ
    @given(mutated(ext))
    def run(data: bytes) -> None:
        fuzzkit.note_input(harness)
        p = _file(ext, data)
        rep = logs.LogReadReport(str(p), ext)
        try:
            n = _drain(logs.iter_frames(p, tolerant=True, report=rep))
        except (Exception, HangError) as exc:
            fuzzkit.note_escape(harness + " tolerant", exc, data)
            raise AssertionError(f"tolerant read raised {exc!r}") from None
        assert rep.frames == n and (rep.complete or rep.error)
        try:
            strict = _drain(logs.iter_frames(p))
        except ValueError as exc:
            assert not rep.complete and str(exc)
        except (Exception, HangError) as exc:
            fuzzkit.note_escape(harness + " strict", exc, data)
            raise AssertionError(f"strict read raised {exc!r}") from None
        else:
            assert rep.complete and strict == n

    run()


@pytest.mark.parametrize("ext", sorted(RAW))
def test_python_can_readers_record_what_escapes(ext: str) -> None:
    harness = f"python-can {RAW[ext].__name__}"

    @fuzzkit.FUZZ
    @given(mutated(ext))
    def run(data: bytes) -> None:
        fuzzkit.note_input(harness)
        p = _file(ext, data)
        logging.disable(logging.CRITICAL)  # python-can logs each bad line/object (memory)
        try:
            with RAW[ext](str(p)) as reader:
                _drain(iter(reader))
        except (Exception, HangError) as exc:  # recorded, not failed: python-can on garbage
            fuzzkit.note_escape(harness, exc, data)
        finally:
            logging.disable(logging.NOTSET)

    run()


CRASHES = Path(__file__).resolve().parent / "crashes"


def test_blf_inner_object_of_size_zero_does_not_hang() -> None:
    pytest.importorskip("bridge.logs", reason="bridge/logs.py is not there yet")
    case = CRASHES / "blf-inner-object-size-0-hangs.blf"
    code = ("import sys; from bridge.logs import iter_frames; "
            "list(iter_frames(sys.argv[1], tolerant=True))")
    try:
        subprocess.run([sys.executable, "-c", code, str(case)], timeout=8, check=False)
    except subprocess.TimeoutExpired:
        pytest.fail("bridge.logs.iter_frames hangs on a BLF with an inner object of size 0")


@pytest.mark.timeout(30)
def test_hang_guard_gets_through_python_cans_logging() -> None:
    # the raw BLF reader loops forever on this file, logging a warning each turn
    case = CRASHES / "blf-inner-object-size-0-hangs.blf"
    with pytest.raises(HangError), BLFReader(str(case)) as reader:
        _drain(iter(reader), hang_s=1)
