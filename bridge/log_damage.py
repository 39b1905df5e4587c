"""Finding where a CAN log is damaged, for :func:`bridge.logs.iter_frames`.

python-can's readers skip what they cannot parse (ASC, TRC), trust what they decompress (BLF) or
loop on some damage (a BLF object of size 0), so a damaged log could lose frames silently or
yield invented ones. Hand-written here, because no library does it: a line wrapper that flags
damaged text lines, a BLF walk over the top-level objects that checks each container, and a
guard against python-can's zero-size-object loop. The parsing itself stays python-can's.
"""

from __future__ import annotations

import re
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import can
from can.io.blf import BLFReader

from bridge.errors import BridgeError
from bridge.mcap_io import CountingReader

_LOG_CONTAINER, _ZLIB = 10, 2  # BLF object type and compression method
BLF_CUT = "BLF object runs past the end of the file (truncated)"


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
        super().__init__(f"line {line}: {why}")


class LineCounter:
    """Text file wrapper that counts the lines a python-can reader has taken.

    With ``hold_partial`` a last line without its newline (a cut file) is kept from the reader
    and noted in ``partial``. For ``.asc`` and ``.trc``, whose python-can readers skip lines they
    cannot parse, it also raises :class:`LineDamageError` on a line (but comments) holding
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

    def __iter__(self) -> LineCounter:
        return self

    def __next__(self) -> str:
        if self.expect is not None:
            raise LineDamageError(self.expect, "not a valid frame line (damaged)")
        text = next(self._f)
        self.line += 1
        if self._hold and not text.endswith("\n") and text.strip().lower() != "end triggerblock":
            self.partial = True
            raise StopIteration
        if text.strip():
            self.last = text.strip()
        if _JUNK.search(text) and not _FREE_TEXT.match(text):
            raise LineDamageError(self.line, "bytes that are not text (damaged)")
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
    want = can.util.dlc2len(msg.dlc) if msg.is_fd else min(msg.dlc, 8)
    return len(msg.data) < want


def blf_damage(path: Path) -> tuple[int, str] | None:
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
