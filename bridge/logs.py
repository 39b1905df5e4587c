"""One frame iterator over every CAN log format the bench meets, strict or tolerant.

The parsers are python-can's (``.log`` candump, ``.asc``, ``.blf``, ``.trc``, ``.csv``) and
:mod:`bridge.mcap_io` (``.mcap``); the format is chosen by the file extension. Hand-written here
is only the tolerant layer: line counting for text formats, a top-level object walk that finds
where a BLF file is cut, and the :class:`LogReadReport`.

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

import re
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import can
from can.io.asc import ASCReader, ASCWriter
from can.io.blf import BLFReader, BLFWriter
from can.io.canutils import CanutilsLogReader, CanutilsLogWriter
from can.io.csv import CSVReader, CSVWriter
from can.io.trc import TRCReader, TRCWriter

from bridge.mcap_io import CountingReader, McapCanWriter, McapScan, iter_mcap_frames, scan_mcap


class _GuardedBLFReader(BLFReader):
    """python-can's BLF reader, refusing objects too small to hold their own header.

    python-can 4.6.1 loops forever on an object of size 0 inside a log container (its position
    never advances): found by our fuzzing, ``tests/fuzz/crashes/``. Each container's objects
    are walked once (headers only) before python-can parses them.
    """

    def _parse_data(self, data: bytes) -> Iterator[can.Message]:
        pos, end = 0, len(data)
        while pos + 16 <= end:
            found = data.find(b"LOBJ", pos, pos + 8)
            if found < 0:
                break  # python-can reports this itself
            obj_size = struct.unpack_from("<I", data, found + 8)[0]
            if obj_size < 16:
                raise ValueError(f"BLF object of size {obj_size} at container offset {found}: "
                                 "expected at least its 16-byte header")
            pos = found + obj_size
        return super()._parse_data(data)


READERS: dict[str, Any] = {
    ".mcap": None,  # bridge.mcap_io
    ".log": CanutilsLogReader,
    ".asc": ASCReader,
    ".blf": _GuardedBLFReader,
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
_LOG_CONTAINER, _ZLIB = 10, 2  # BLF object type and compression method
_BLF_CUT = "BLF object runs past the end of the file (truncated)"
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


#: A line that python-can's ASC reader treats as a frame (its own ``ASC_MESSAGE_REGEX``).
_ASC_FRAME = re.compile(r"\s*\d+\.\d+\s+(\d+\s+(\w+\s+(Tx|Rx)|ErrorFrame)|CANFD)",
                        re.ASCII | re.IGNORECASE)
#: Lines free text may fill (comments, the ASC date line); every other line is written by a
#: machine in ASCII.
_FREE_TEXT = re.compile(r"\s*(//|;|date\s)", re.IGNORECASE)
#: Bytes no text log holds in an event line: control characters and undecodable bytes.
_JUNK = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ufffd]")


class _LineDamageError(ValueError):
    """A damaged line of a text log (``line`` is 1-based)."""

    def __init__(self, line: int, why: str) -> None:
        self.line = line
        super().__init__(f"line {line}: {why}")


class _LineCounter:
    """Text file wrapper that counts the lines a python-can reader has taken.

    With ``hold_partial`` a last line without its newline (a cut file) is kept from the reader
    and noted in ``partial``. For ``.asc`` and ``.trc``, whose python-can readers skip lines they
    cannot parse, it also raises :class:`_LineDamageError` on a line (but comments) holding
    bytes no text log has (control characters, bytes that are not UTF-8), and on a line the
    reader took for a frame that gave none (``expect`` is set on such a line and cleared by
    each frame yielded).
    """

    def __init__(self, f: IO[str], hold_partial: bool, fmt: str = "") -> None:
        self._f = f
        self._hold = hold_partial
        self._fmt = fmt
        self.line = 0
        self.partial = False
        self.last = ""
        self.expect: int | None = None

    def __iter__(self) -> _LineCounter:
        return self

    def __next__(self) -> str:
        if self.expect is not None:
            raise _LineDamageError(self.expect, "not a valid frame line (damaged)")
        text = next(self._f)
        self.line += 1
        if self._hold and not text.endswith("\n") and text.strip().lower() != "end triggerblock":
            self.partial = True
            raise StopIteration
        if text.strip():
            self.last = text.strip()
        if _JUNK.search(text) and not _FREE_TEXT.match(text):
            raise _LineDamageError(self.line, "bytes that are not text (damaged)")
        if self._fmt in (".asc", ".trc"):
            if self._fmt == ".asc" and _ASC_FRAME.match(text):
                self.expect = self.line
            # PEAK ends a .trc without a newline; a cut one ends in a line that gives no frame
            if self._fmt == ".trc" and not text.endswith("\n") and text.strip() and (
                    not text.lstrip().startswith(";")):
                self.expect = self.line
        return text

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


class _BlfCounting(CountingReader):
    """A :class:`CountingReader` that also remembers where the last BLF object header began."""

    def __init__(self, raw: IO[bytes]) -> None:
        super().__init__(raw)
        self.obj_start = 0

    def read(self, n: int = -1) -> bytes:
        if n == 16:  # python-can reads each object's base header alone
            self.obj_start = self.count
        return super().read(n)


def _short(msg: can.Message) -> bool:
    """A data frame with fewer data bytes than its dlc says (a cut or damaged text line)."""
    if msg.is_remote_frame or msg.is_error_frame:
        return False
    want = can.util.dlc2len(msg.dlc) if msg.is_fd else min(msg.dlc, 8)
    return len(msg.data) < want


def _blf_damage(path: Path) -> tuple[int, str] | None:
    """``(offset, why)`` of the first damaged top-level BLF object, or None.

    Damaged: it runs past the end of the file, has no ``LOBJ`` header, or is a zlib container
    that does not decompress whole to its stated size. python-can decompresses a container
    without checking the end of the zlib stream (its checksum), so a corrupted container would
    otherwise yield invented frames. The extra decompression costs ~1.5% of a read (85 ms
    against 6.2 s for a 300,000-frame, 2.5 MB file on the loaded 2-CPU host).
    """
    size = path.stat().st_size
    with path.open("rb") as f:
        head = f.read(8)
        if len(head) < 8 or head[:4] != b"LOGG":
            return 0, "no BLF file header (LOGG)"
        pos = struct.unpack_from("<I", head, 4)[0]
        while pos < size:
            f.seek(pos)
            obj = f.read(16)
            if len(obj) < 16 or obj[:4] != b"LOBJ":
                return pos, "no BLF object header (LOBJ) where one should start"
            obj_size, obj_type = struct.unpack_from("<II", obj, 8)
            if obj_size < 16 or pos + obj_size > size:
                return pos, _BLF_CUT
            if not 0 < obj_type <= 1000:  # BLF object types are small numbers (container: 10)
                return pos, f"BLF object of type {obj_type}: expected a known object type"
            if obj_type == _LOG_CONTAINER:
                body = f.read(obj_size - 16)
                method, stated = struct.unpack_from("<HxxxxxxI", body)
                if method == _ZLIB:
                    try:
                        n = len(zlib.decompress(body[16:]))
                    except zlib.error as exc:
                        return pos, f"BLF container does not decompress ({exc})"
                elif method == 0:
                    n = len(body) - 16
                else:
                    return pos, f"BLF container compression method {method}: expected 0 or 2"
                if n != stated:
                    return pos, f"BLF container holds {n} bytes: expected {stated}"
            pos += obj_size + obj_size % 4
    return None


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
    counter: _LineCounter | None = None
    blf: _BlfCounting | None = None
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
            damage = _blf_damage(p)
            rep.stopped_at = None if damage is None else damage[0]
            # a file cut short (a killed logger): the zlib stream of its last container is
            # whole up to the cut, so python-can's partial decompression of it is exact
            cut = damage is not None and damage[1] == _BLF_CUT
            blf = _BlfCounting(p.open("rb"))
            with _GuardedBLFReader(blf) as reader:  # type: ignore[arg-type]
                for msg in reader:
                    if damage is not None and blf.obj_start >= damage[0] and not cut:
                        break  # frames from the damaged object on would be invented
                    rep.frames += 1
                    yield msg
            if damage is not None:
                rep.complete, rep.error = False, damage[1]
        else:
            with p.open("r", encoding="utf-8", errors="replace") as f:
                counter = _LineCounter(f, hold_partial=fmt in (".log", ".csv", ".asc"), fmt=fmt)
                with READERS[fmt](counter) as reader:
                    for msg in reader:
                        counter.expect = None
                        if fmt in (".asc", ".trc") and _short(msg):  # python-can pads nothing
                            raise _LineDamageError(counter.line, f"frame of dlc {msg.dlc} with "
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
        if isinstance(exc, _LineDamageError):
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
