"""One frame iterator over every CAN log format the bench meets, strict or tolerant.

The parsers are python-can's (``.log`` candump, ``.asc``, ``.blf``, ``.trc``, ``.csv``) and
:mod:`bridge.mcap_io` (``.mcap``); the format is chosen by the file extension. Hand-written here
is only the tolerant layer: where a file is damaged (:mod:`bridge.log_damage`: damaged text
lines, cut or corrupted BLF objects) and the :class:`LogReadReport`.

What each format keeps (python-can 4.6.1 writers, checked by ``tests/unit/test_logs.py``):

========  =====================================================================================
format    keeps (loses)
========  =====================================================================================
.mcap     everything, timestamps bit-exact
.blf      id, flags, FD/brs/esi, dlc, data, int channel, direction, ns (FD flag and direction
          of error frames)
.asc      as .blf at 1 us, times relative to the first frame
.log      candump: FD/brs/esi, remote, error, 1 us (channel becomes ``"canN"``, none for error
          frames; remote dlc; FD flag/direction of error frames)
.trc      classic data frames and direction (FD, remote, error frames dropped; channel + 1)
.csv      id, extended, remote, error, dlc, data, timestamp (FD flags, channel, direction)
========  =====================================================================================

Malformed frames (classic dlc > 8, FD remote, 11-bit id > 0x7FF) survive only .mcap and .blf.
See ``docs/bridge-logging.md``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
from can.io.asc import ASCReader, ASCWriter
from can.io.blf import BLFWriter
from can.io.canutils import CanutilsLogReader, CanutilsLogWriter
from can.io.csv import CSVReader, CSVWriter
from can.io.trc import TRCReader, TRCWriter

from bridge.log_damage import (
    BLF_CUT,
    BlfCounting,
    GuardedBLFReader,
    LineCounter,
    LineDamageError,
    blf_damage,
    short_frame,
)
from bridge.mcap_io import McapCanWriter, McapScan, iter_mcap_frames, scan_mcap

READERS: dict[str, Any] = {
    ".mcap": None,  # bridge.mcap_io
    ".log": CanutilsLogReader,
    ".asc": ASCReader,
    ".blf": GuardedBLFReader,
    ".trc": TRCReader,
    ".csv": CSVReader,
}
WRITERS: dict[str, Any] = {
    ".mcap": McapCanWriter,
    ".log": CanutilsLogWriter,
    ".asc": ASCWriter,
    ".blf": BLFWriter,
    ".trc": TRCWriter,
    ".csv": CSVWriter,
}
#: Formats whose writers leave a 0-byte file for 0 frames (an empty file is a valid empty log).
EMPTY_OK = frozenset({".log", ".trc"})
#: Which frame kinds each writer keeps (see the module table).
KEEPS: dict[str, frozenset[str]] = {
    ".mcap": frozenset({"fd", "remote", "error"}),
    ".blf": frozenset({"fd", "remote", "error"}),
    ".asc": frozenset({"fd", "remote", "error"}),
    ".log": frozenset({"fd", "remote", "error"}),
    ".trc": frozenset(),
    ".csv": frozenset({"remote", "error"}),
}


def log_format(path: str | Path, *, write: bool = False) -> str:
    """The format key (lower-case extension) of ``path``; ``ValueError`` if unsupported."""
    ext = Path(path).suffix.lower()
    table = WRITERS if write else READERS
    if ext not in table:
        what = "write" if write else "read"
        raise ValueError(
            f"{path}: cannot {what} log format {ext or '(no extension)'!r}; "
            f"supported: {', '.join(sorted(table))}"
        )
    return ext


@dataclass
class LogReadReport:
    """Outcome of reading one log.

    ``stopped_at`` is a byte offset (``unit == "byte"``: mcap, blf) or a 1-based line number
    (``unit == "line"``: text formats) of the first damage; ``None`` when ``complete``.
    """

    path: str
    format: str
    frames: int = 0
    complete: bool = True
    error: str | None = None
    stopped_at: int | None = None
    unit: str = "byte"

    def __str__(self) -> str:
        if self.complete:
            return f"{self.path}: {self.frames} frames, complete"
        return (
            f"{self.path}: {self.frames} frames read, stopped at {self.unit} {self.stopped_at}: "
            f"{self.error}"
        )


def iter_frames(
    path: str | Path, *, tolerant: bool = False, report: LogReadReport | None = None
) -> Iterator[can.Message]:
    """Yield every frame of the log at ``path`` as python-can reads it.

    Parameters
    ----------
    path
        A ``.mcap``, ``.log`` (candump), ``.asc``, ``.blf``, ``.trc`` or ``.csv`` file.
    tolerant
        Stop quietly at the first damage instead of raising ``ValueError``.
    report
        Filled with the frame count and where reading stopped.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing file, unknown extension, or (strict mode) a damaged/truncated file.
    """
    p = Path(path)
    fmt = log_format(p)
    if p.is_dir():
        raise IsADirectoryError(f"{p}: is a directory: expected a {fmt} log file")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such log file")
    rep = report if report is not None else LogReadReport(str(p), fmt)
    rep.path, rep.format, rep.frames = str(p), fmt, 0
    rep.unit = "byte" if fmt in (".mcap", ".blf") else "line"
    if p.stat().st_size == 0:
        if fmt in EMPTY_OK:
            return
        rep.complete, rep.stopped_at = False, 0
        rep.error = f"empty file (0 bytes): expected a {fmt} log with its header"
        if not tolerant:
            raise ValueError(str(rep))
        return
    counter: LineCounter | None = None
    blf: BlfCounting | None = None
    try:
        if fmt == ".mcap":
            scan = McapScan()
            with p.open("rb") as f:
                try:
                    for msg in iter_mcap_frames(f, scan):
                        rep.frames += 1
                        yield msg
                except ValueError:
                    rep.stopped_at = scan.offset  # start of the chunk holding the bad record
                    raise
            if not scan.complete:
                rep.complete, rep.error, rep.stopped_at = False, scan.error, scan.offset
        elif fmt == ".blf":
            damage = blf_damage(p)
            rep.stopped_at = None if damage is None else damage[0]
            # a file cut short (a killed logger): the zlib stream of its last container is
            # whole up to the cut, so python-can's partial decompression of it is exact
            cut = damage is not None and damage[1] == BLF_CUT
            blf = BlfCounting(p.open("rb"))
            with GuardedBLFReader(blf) as reader:  # type: ignore[arg-type]
                for msg in reader:
                    if damage is not None and blf.obj_start >= damage[0] and not cut:
                        break  # frames from the damaged object on would be invented
                    rep.frames += 1
                    yield msg
            if damage is not None:
                rep.complete, rep.error = False, damage[1]
        else:
            with p.open("r", encoding="utf-8", errors="replace") as f:
                counter = LineCounter(f, hold_partial=fmt in (".log", ".csv", ".asc"), fmt=fmt)
                with READERS[fmt](counter) as reader:
                    for msg in reader:
                        counter.expect = None
                        if fmt in (".asc", ".trc") and short_frame(msg):  # python-can pads nothing
                            raise LineDamageError(counter.line, f"frame of dlc {msg.dlc} with "
                                                   f"{len(msg.data)} data bytes (damaged)")
                        rep.frames += 1
                        yield msg
            if counter.partial:
                rep.complete, rep.stopped_at = False, counter.line
                rep.error = "last line has no newline (file cut short); its frame is not read"
            elif fmt == ".asc" and counter.last.lower() != "end triggerblock":
                rep.complete, rep.stopped_at = False, counter.line
                rep.error = "no 'End TriggerBlock' line (file cut short)"
    except (ValueError, IndexError, KeyError, struct.error, EOFError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        rep.complete = False
        rep.error = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, LineDamageError):
            rep.error, rep.stopped_at = str(exc).split(": ", 1)[1], exc.line
        elif counter is not None:
            rep.stopped_at = counter.line
            rep.error = f"not a valid {fmt} frame line ({type(exc).__name__}: {exc})"
        elif blf is not None:
            rep.stopped_at = blf.obj_start if rep.stopped_at is None else rep.stopped_at
        elif rep.stopped_at is None:
            rep.stopped_at = 0
    except Exception as exc:  # python-can's BLFParseError and friends
        rep.complete = False
        rep.error = f"{type(exc).__name__}: {exc}"
        if counter is not None:
            rep.stopped_at = counter.line
        elif blf is not None:
            rep.stopped_at = rep.stopped_at if rep.stopped_at is not None else blf.obj_start
    if not rep.complete and not tolerant:
        raise ValueError(str(rep))


def read_frames(
    path: str | Path, *, tolerant: bool = False
) -> tuple[list[can.Message], LogReadReport]:
    """All frames of ``path`` and the :class:`LogReadReport` (see :func:`iter_frames`)."""
    rep = LogReadReport(str(path), Path(path).suffix.lower())
    frames = list(iter_frames(path, tolerant=tolerant, report=rep))
    return frames, rep


def read_mcap_tolerant(
    path: str | Path, report: LogReadReport | None = None
) -> Iterator[tuple[str, int, bytes]]:
    """Yield ``(topic, log_time_ns, json_bytes)`` of every readable message of an MCAP file,
    in file order, also from a file whose writer was killed; ``report`` says where it stopped
    (``frames`` counts every message here, not only CAN frames)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such MCAP file")
    rep = report if report is not None else LogReadReport(str(p), ".mcap")
    scan = McapScan()
    with p.open("rb") as f:
        for ch, msg in scan_mcap(f, scan):
            rep.frames += 1
            yield ch.topic, msg.log_time, msg.data
    rep.complete = scan.complete
    if not scan.complete:
        rep.error, rep.stopped_at = scan.error, scan.offset


def write_frames(path: str | Path, frames: Iterable[can.Message]) -> int:
    """Write ``frames`` to ``path`` in the format of its extension; returns the count written.

    The writer drops what its format cannot hold (see the module table); the file is closed
    on every exit path.
    """
    fmt = log_format(path, write=True)
    n = 0
    with WRITERS[fmt](str(path)) as writer:
        for msg in frames:
            writer.on_message_received(msg)
            n += 1
    return n


def unsupported(fmt: str, msg: can.Message) -> str | None:
    """Why format ``fmt`` cannot hold ``msg`` (``"fd"``, ``"remote"``, ``"error"``), or None."""
    keeps = KEEPS[fmt]
    for kind, flag in (
        ("fd", msg.is_fd),
        ("remote", msg.is_remote_frame),
        ("error", msg.is_error_frame),
    ):
        if flag and kind not in keeps:
            return kind
    return None
