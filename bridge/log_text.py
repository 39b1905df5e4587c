"""Text CAN logs read line by line: a damaged line is skipped and counted, or ends a strict
read, and the read goes on after it.

The frames are parsed by python-can's readers (candump ``-l``, ASC, TRC; candump's screen
formats rewritten to ``-l`` lines by :mod:`bridge.candump_text`) and by :mod:`bridge.log_csv`.
Hand-written here is only the loop that lets a python-can reader go on after a line it
raised on (:func:`python_can_text`).
"""

from __future__ import annotations

import gzip
import struct
import sys
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import can
from can.io.canutils import CanutilsLogReader

from bridge.candump_text import CandumpTranslator
from bridge.log_csv import iter_csv
from bridge.log_damage import (
    LineCounter,
    LineDamageError,
    LogReadReport,
    ResumableASCReader,
    ResumableTRCReader,
    short_frame,
)

_READERS: dict[str, Any] = {".log": CanutilsLogReader, ".asc": ResumableASCReader,
                            ".trc": ResumableTRCReader}


def open_text(p: Path | None, fmt: str) -> IO[str]:
    if p is None:
        return sys.stdin
    if fmt.endswith(".gz"):
        return gzip.open(p, "rt", encoding="utf-8", errors="replace")
    return p.open("r", encoding="utf-8", errors="replace")


def text_frames(p: Path | None, fmt: str, rep: LogReadReport,
                 tolerant: bool) -> Iterator[can.Message]:
    """Frames of a text log; a damaged line is skipped and counted, or ends a strict read."""
    base = fmt[:-3] if fmt.endswith(".gz") else fmt

    def on_damage(line: int, why: str) -> None:
        if not tolerant:
            raise LineDamageError(line, why)
        rep.damage(line, why)

    f = open_text(p, fmt)
    counter = LineCounter(f, hold_partial=base in (".log", ".csv", ".asc"), fmt=base,
                          on_damage=on_damage,
                          translate=CandumpTranslator() if base == ".log" else None)
    try:
        if base == ".csv":
            for msg in iter_csv(counter, on_damage, lambda: counter.line):
                rep.frames += 1
                yield msg
        else:
            # ASC: absolute times from the header's date, not from 0 (python-can's default)
            kw = {"relative_timestamp": False} if base == ".asc" else {}
            reader = _READERS[base](counter, **kw)
            yield from python_can_text(reader, counter, base, rep, on_damage)
        if counter.partial:
            raise LineDamageError(counter.line, "last line has no newline (file cut short); "
                                  "its frame is not read")
        if base == ".asc" and counter.last.lower() != "end triggerblock":
            raise LineDamageError(counter.line, "no 'End TriggerBlock' line (file cut short)")
    except LineDamageError as exc:  # strict: the first damaged line; or a cut file
        rep.damage(exc.line, exc.why, stop=True)
    except (OSError, zlib.error) as exc:  # a gzip stream cut short or corrupted
        rep.damage(counter.line, f"compressed stream damaged ({type(exc).__name__}: {exc})",
                   stop=True)
    except EOFError as exc:
        rep.damage(counter.line, f"compressed stream cut short ({exc})", stop=True)
    finally:
        if f is not sys.stdin:
            f.close()


def python_can_text(reader: Any, counter: LineCounter, base: str, rep: LogReadReport,
                     on_damage: Callable[[int, str], None]) -> Iterator[can.Message]:
    """A python-can text reader's frames; where it raises on a line, that line is damage and
    the reader goes on with the next one (the readers keep their header state)."""
    while True:
        at = counter.line
        try:
            for msg in reader:
                counter.expect = None
                if base in (".asc", ".trc") and short_frame(msg):  # python-can pads nothing
                    on_damage(counter.line, f"frame of dlc {msg.dlc} with {len(msg.data)} "
                              "data bytes (damaged)")
                    continue
                rep.frames += 1
                yield msg
            return
        except LineDamageError:
            raise
        except (ValueError, IndexError, KeyError, TypeError, struct.error) as exc:
            counter.expect = None
            if counter.line == at:  # raised without taking a line: it would raise again
                raise LineDamageError(counter.line, f"not a valid {base} file "
                                      f"({type(exc).__name__}: {exc})") from None
            on_damage(counter.line, f"not a valid {base} frame line "
                      f"({type(exc).__name__}: {exc})")
            reader.resumed = True
