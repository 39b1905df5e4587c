"""Finding where a CAN log is damaged, for :func:`bridge.logs.iter_frames`.

python-can's readers skip what they cannot parse (ASC, TRC), trust what they decompress (BLF) or
loop on some damage (a BLF object of size 0), so a damaged log could lose frames silently or
yield invented ones. Hand-written here, because no library does it: a line wrapper that flags
damaged text lines, a BLF walk over the top-level objects that checks each container, and a
guard against python-can's zero-size-object loop. The parsing itself stays python-can's.
"""

from __future__ import annotations

import gzip
import re
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import can
from can.io.asc import ASCReader
from can.io.blf import BLFReader
from can.io.trc import TRCReader

from bridge.errors import BridgeError
from bridge.mcap_io import CountingReader

_LOG_CONTAINER, _ZLIB = 10, 2  # BLF object type and compression method
BLF_CUT = "BLF object runs past the end of the file (truncated)"


@dataclass
class LogReadReport:
    """Outcome of reading one log.

    Damaged lines (text formats) and damaged frame records (MCAP) are skipped and counted in
    ``skipped``; damage a reader cannot step over (a cut file, a corrupted MCAP chunk or BLF
    container) ends the read (``truncated``). ``stopped_at`` is where the first damage is, a
    byte offset (``unit == "byte"``: mcap, blf, mf4) or a 1-based line number (``unit ==
    "line"``: text formats), and ``error`` says what it is; both ``None`` when ``complete``.
    """

    path: str
    format: str
    frames: int = 0
    complete: bool = True
    error: str | None = None
    stopped_at: int | None = None
    unit: str = "byte"
    skipped: int = 0
    truncated: bool = False

    def damage(self, where: int, why: str, *, stop: bool = False) -> None:
        """Note damage at ``where``; ``stop``: the read ends there."""
        if self.complete:
            self.complete, self.stopped_at, self.error = False, where, why
        if stop:
            self.truncated = True
        else:
            self.skipped += 1

    def detail(self) -> str:
        """Where the damage is and what it is: ``"stopped at line 9: why"`` or ``"skipped 2
        damaged lines, the first at line 9: why"`` (``""`` when ``complete``)."""
        if self.complete:
            return ""
        what = "record" if self.unit == "byte" else "line"
        s = "s" if self.skipped > 1 else ""
        if self.skipped and not self.truncated:
            return (f"skipped {self.skipped} damaged {what}{s}, the first at {self.unit} "
                    f"{self.stopped_at}: {self.error}")
        more = f" (after skipping {self.skipped} damaged {what}{s})" if self.skipped else ""
        return f"stopped at {self.unit} {self.stopped_at}: {self.error}{more}"

    def __str__(self) -> str:
        if self.complete:
            return f"{self.path}: {self.frames} frames, complete"
        return f"{self.path}: {self.frames} frames read, {self.detail()}"


class GuardedBLFReader(BLFReader):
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


class ResumableASCReader(ASCReader):
    """python-can's ASC reader that can go on after a line it raised on.

    Iterating it again after an exception continues with the next line, keeping what the
    header said (base, start time): the header is read once.
    """

    resumed = False

    def _extract_header(self) -> None:
        if not self.resumed:
            super()._extract_header()


class ResumableTRCReader(TRCReader):
    """python-can's TRC reader that can go on after a line it raised on (see
    :class:`ResumableASCReader`)."""

    resumed = False

    def _extract_header(self) -> str:
        if self.resumed:
            return None  # type: ignore[return-value]  # python-can checks for None
        return super()._extract_header()


#: A line that python-can's ASC reader treats as a frame (its own ``ASC_MESSAGE_REGEX``).
_ASC_FRAME = re.compile(r"\s*\d+\.\d+\s+(\d+\s+(\w+\s+(Tx|Rx)|ErrorFrame)|CANFD)",
                        re.ASCII | re.IGNORECASE)
#: Lines free text may fill (comments, the ASC date line); every other line is written by a
#: machine in ASCII.
_FREE_TEXT = re.compile(r"\s*(//|;|date\s)", re.IGNORECASE)
#: Bytes no text log holds in an event line: control characters and undecodable bytes.
_JUNK = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ufffd]")


class LineDamageError(BridgeError, ValueError):
    """A damaged line of a text log (``line`` is 1-based)."""

    def __init__(self, line: int, why: str) -> None:
        self.line = line
        self.why = why
        super().__init__(f"line {line}: {why}")


def raise_damage(line: int, why: str) -> None:
    """The strict ``on_damage`` of :class:`LineCounter`: stop at the first damaged line."""
    raise LineDamageError(line, why)


class LineCounter:
    """Text file wrapper that counts the lines a python-can reader has taken and keeps damaged
    lines from it.

    A damaged line goes to ``on_damage(line, why)`` (which may raise, to stop the read) and is
    not handed to the reader. Damaged: a line (but comments) holding bytes no text log has
    (control characters, bytes that are not UTF-8); one ``translate`` rejects (returns None;
    ``""`` skips a harmless line); for ``.asc`` and ``.trc``, whose python-can readers skip
    lines they cannot parse, a line the reader took for a frame that gave none (``expect`` is
    set on such a line and cleared by each frame yielded). With ``hold_partial`` a last line
    without its newline (a cut file) is kept from the reader and noted in ``partial``.
    """

    def __init__(self, f: IO[str] | Iterator[str], hold_partial: bool, fmt: str = "",
                 on_damage: Callable[[int, str], None] = raise_damage,
                 translate: Callable[[str], str | None] | None = None) -> None:
        self._f = f
        self._hold = hold_partial
        self._fmt = fmt
        self._on_damage = on_damage
        self._translate = translate
        self.line = 0
        self.partial = False
        self.last = ""
        self.expect: int | None = None

    def __iter__(self) -> LineCounter:
        return self

    def damage(self, line: int, why: str) -> None:
        """Report damage at ``line`` (1-based)."""
        self._on_damage(line, why)

    def __next__(self) -> str:
        while True:
            if self.expect is not None:
                line, self.expect = self.expect, None
                self.damage(line, "not a valid frame line (damaged)")
            text = next(self._f)
            self.line += 1
            if self._hold and not text.endswith("\n") and (
                    text.strip().lower() != "end triggerblock"):
                self.partial = True
                raise StopIteration
            if text.strip():
                self.last = text.strip()
            if _JUNK.search(text) and not _FREE_TEXT.match(text):
                self.damage(self.line, "bytes that are not text (damaged)")
                continue
            if self._translate is not None:
                out = self._translate(text)
                if out is None:
                    self.damage(self.line, "not a frame line of any candump format (damaged)")
                    continue
                if not out:
                    continue
                return out + "\n"
            if self._fmt == ".asc" and _ASC_FRAME.match(text):
                self.expect = self.line
            # PEAK ends a .trc without a newline; a cut one ends in a line that gives no frame
            if self._fmt == ".trc" and not text.endswith("\n") and text.strip() and (
                    not text.lstrip().startswith(";")):
                self.expect = self.line
            return text

    def close(self) -> None:
        close = getattr(self._f, "close", None)
        if close is not None:
            close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


class BlfCounting(CountingReader):
    """A :class:`CountingReader` that also remembers where the last BLF object header began."""

    def __init__(self, raw: IO[bytes]) -> None:
        super().__init__(raw)
        self.obj_start = 0

    def read(self, n: int = -1) -> bytes:
        if n == 16:  # python-can reads each object's base header alone
            self.obj_start = self.count
        return super().read(n)


def short_frame(msg: can.Message) -> bool:
    """A data frame with fewer data bytes than its dlc says (a cut or damaged text line)."""
    if msg.is_remote_frame or msg.is_error_frame:
        return False
    want = msg.dlc if msg.is_fd else min(msg.dlc, 8)  # python-can: an FD dlc is the length
    return len(msg.data) < want


def blf_damage(path: Path) -> tuple[int, str] | None:
    """``(offset, why)`` of the first damaged top-level BLF object of ``path`` (``.blf`` or
    ``.blf.gz``), or None.

    Damaged: it runs past the end of the file, has no ``LOBJ`` header, or is a zlib container
    that does not decompress whole to its stated size. python-can decompresses a container
    without checking the end of the zlib stream (its checksum), so a corrupted container would
    otherwise yield invented frames. The extra decompression costs ~1.5% of a read (85 ms
    against 6.2 s for a 300,000-frame, 2.5 MB file on the loaded 2-CPU host).
    """
    gz = path.suffix.lower() == ".gz"
    with gzip.open(path, "rb") if gz else path.open("rb") as f:
        if gz:  # the size of the BLF inside: read through once (gzip cannot seek from the end)
            size = 0
            try:
                while chunk := f.read(1 << 20):
                    size += len(chunk)
            except (EOFError, OSError, zlib.error):
                pass  # a cut or damaged stream: the BLF is what decompresses, checked below
            f.seek(0)
        else:
            size = path.stat().st_size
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
                return pos, BLF_CUT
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
