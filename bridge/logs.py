"""One frame iterator over every CAN log format the bench meets, strict or tolerant.

The parsers are python-can's (``.log`` candump, ``.asc``, ``.blf``, ``.trc``, ``.mf4``), the
bench's CSV (:mod:`bridge.log_csv`) and :mod:`bridge.mcap_io` (``.mcap``); the format is chosen
by the file extension, text formats also gzipped (``NAME.asc.gz``), ``"-"`` is candump text on
standard input. A ``.log`` holds any layout candump prints (:mod:`bridge.candump_text`).
Hand-written here is only the tolerant layer: damaged lines and records are skipped and
counted, damage no reader steps over ends the read (:mod:`bridge.log_text`,
:mod:`bridge.log_damage`), and the :class:`LogReadReport`.

What each format keeps (python-can 4.6.1 writers, checked by ``tests/unit/test_logs.py`` and
``tests/unit/test_log_roundtrip.py``):

========  =====================================================================================
format    keeps (loses)
========  =====================================================================================
.mcap     everything, timestamps bit-exact
.csv      everything, timestamps exact (python-can's seven columns, then direction, FD flags,
          channel)
.blf      id, flags, FD/brs/esi, dlc, data, int channel, direction, ns (FD flag and direction
          of error frames)
.asc      as .blf at 1 us, absolute times from the header's date
.log      candump: FD/brs/esi, remote, error, direction, 1 us (channel becomes ``"canN"``, none
          for error frames; remote dlc; FD flag/direction of error frames)
.mf4      as .blf (channels 0..255 only)
.trc      classic data frames and direction (FD, remote, error frames dropped; channel + 1)
========  =====================================================================================

Malformed frames (classic dlc > 8, FD remote, 11-bit id > 0x7FF) survive only .mcap, .csv
and .blf. See ``docs/bridge-logging.md``.
"""

from __future__ import annotations

import gzip
import importlib.util
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any, cast

import can
from can.io.asc import ASCWriter
from can.io.blf import BLFWriter
from can.io.canutils import CanutilsLogReader, CanutilsLogWriter
from can.io.trc import TRCWriter

from bridge.log_csv import BenchCSVWriter
from bridge.log_damage import (
    BLF_CUT,
    BlfCounting,
    GuardedBLFReader,
    LogReadReport,
    ResumableASCReader,
    ResumableTRCReader,
    blf_damage,
)
from bridge.log_text import text_frames
from bridge.mcap_io import McapCanWriter, McapScan, iter_mcap_records, scan_mcap

#: The formats read and written, by extension; ``NAME.<text format>.gz`` too (see ``GZIP``).
READERS: dict[str, Any] = {
    ".mcap": None,  # bridge.mcap_io
    ".log": CanutilsLogReader,  # and every candump screen format (bridge.candump_text)
    ".asc": ResumableASCReader,
    ".blf": GuardedBLFReader,
    ".trc": ResumableTRCReader,
    ".csv": None,  # bridge.log_csv
    ".mf4": None,  # python-can's MF4Reader, with the optional asammdf
}
WRITERS: dict[str, Any] = {
    ".mcap": McapCanWriter,
    ".log": CanutilsLogWriter,
    ".asc": ASCWriter,
    ".blf": BLFWriter,
    ".trc": TRCWriter,
    ".csv": BenchCSVWriter,
    ".mf4": None,  # python-can's MF4Writer, with the optional asammdf
}
#: Text formats read and written gzipped as ``NAME.asc.gz`` etc., as python-can's
#: ``LogReader``/``Logger`` do (python-can refuses to gzip BLF; MCAP and MF4 compress inside).
GZIP = (".asc", ".log", ".csv", ".trc")
TEXT = frozenset(GZIP)
#: Formats whose writers leave a 0-byte file for 0 frames (an empty file is a valid empty log).
EMPTY_OK = frozenset({".log", ".trc"})
#: Which frame kinds each writer keeps (see the module table).
KEEPS: dict[str, frozenset[str]] = {
    ".mcap": frozenset({"fd", "remote", "error"}),
    ".blf": frozenset({"fd", "remote", "error"}),
    ".asc": frozenset({"fd", "remote", "error"}),
    ".log": frozenset({"fd", "remote", "error"}),
    ".trc": frozenset(),
    ".csv": frozenset({"fd", "remote", "error"}),
    ".mf4": frozenset({"fd", "remote", "error"}),
}
STDIN = "-"


def _have_asammdf() -> bool:
    return importlib.util.find_spec("asammdf") is not None


def log_format(path: str | Path, *, write: bool = False) -> str:
    """The format key of ``path``: its lower-case extension, ``".asc.gz"`` for a gzipped text
    log; ``"-"`` (standard input, read only) is candump text, ``".log"``.

    Raises
    ------
    ValueError
        An extension that is not supported, or ``.mf4`` without the asammdf package.
    """
    if str(path) == STDIN and not write:
        return ".log"
    p = Path(path)
    ext = p.suffix.lower()
    inner = Path(p.stem).suffix.lower() if ext == ".gz" else ""
    table = WRITERS if write else READERS
    if ext == ".gz" and (inner in GZIP or (inner == ".blf" and not write)):
        return inner + ext  # python-can reads a gzipped BLF but refuses to write one
    if ext not in table:
        what = "write" if write else "read"
        shown = ext if ext != ".gz" else (inner + ext if inner else ext)
        raise ValueError(
            f"{path}: cannot {what} log format {shown or '(no extension)'!r}; "
            f"supported: {', '.join(sorted(table))}, and {', '.join(GZIP)} gzipped (.gz)"
            + ("" if write else "; .blf.gz to read")
        )
    if ext == ".mf4" and not _have_asammdf():
        raise ValueError(f"{path}: .mf4 logs need the optional asammdf package: "
                         "pip install 'suspension-bench[mf4]'")
    return ext


def base_format(fmt: str) -> str:
    """``".asc"`` for ``".asc.gz"``: the format inside the compression."""
    return fmt[:-3] if fmt.endswith(".gz") else fmt


def iter_frames(
    path: str | Path, *, tolerant: bool = False, report: LogReadReport | None = None
) -> Iterator[can.Message]:
    """Yield every frame of the log at ``path`` as python-can reads it.

    Parameters
    ----------
    path
        A ``.mcap``, ``.log`` (candump, any of its output formats), ``.asc``, ``.blf``,
        ``.trc``, ``.csv`` or ``.mf4`` file, a gzipped text log (``.asc.gz`` ...), or ``"-"``
        for candump text on standard input.
    tolerant
        Skip damaged lines and records (counted in ``report``) and stop quietly at damage no
        reader can step over, instead of raising ``ValueError`` at the first damage.
    report
        Filled with the frame count and the damage found.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing file, unknown extension, or (strict mode) a damaged/truncated file.
    """
    fmt = log_format(path)
    p = None if str(path) == STDIN else Path(path)
    if p is not None and p.is_dir():
        raise IsADirectoryError(f"{p}: is a directory: expected a {fmt} log file")
    if p is not None and not p.is_file():
        raise FileNotFoundError(f"{p}: no such log file")
    rep = report if report is not None else LogReadReport(str(path), fmt)
    rep.path, rep.format, rep.frames = str(path), fmt, 0
    rep.unit = "line" if base_format(fmt) in TEXT else "byte"
    if p is not None and p.stat().st_size == 0:
        if fmt in EMPTY_OK:
            return
        rep.damage(0, f"empty file (0 bytes): expected a {fmt} log with its header", stop=True)
        if not tolerant:
            raise ValueError(str(rep))
        return
    if base_format(fmt) in TEXT:
        yield from text_frames(p, fmt, rep, tolerant)
    elif fmt == ".mcap":
        assert p is not None
        yield from _mcap_frames(p, rep, tolerant)
    elif fmt == ".mf4":
        assert p is not None
        yield from _mf4_frames(p, rep)
    else:
        assert p is not None
        yield from _blf_frames(p, rep)
    if not rep.complete and not tolerant:
        raise ValueError(str(rep))


def _mcap_frames(p: Path, rep: LogReadReport, tolerant: bool) -> Iterator[can.Message]:
    scan = McapScan()
    with p.open("rb") as f:
        for msg, bad in iter_mcap_records(f, scan):
            if msg is None:
                rep.damage(scan.offset, bad or "damaged")  # the start of the chunk holding it
                if not tolerant:
                    return
                continue
            rep.frames += 1
            yield msg
    if not scan.complete:
        rep.damage(scan.offset, scan.error or "damaged", stop=True)


def _mf4_frames(p: Path, rep: LogReadReport) -> Iterator[can.Message]:
    from can.io.mf4 import MF4Reader

    try:
        reader = MF4Reader(str(p))
    except Exception as exc:  # asammdf raises many types on a file it cannot open
        rep.damage(0, f"not a readable MF4 file ({type(exc).__name__}: {exc})", stop=True)
        return
    try:
        for msg in reader:
            rep.frames += 1
            yield msg
    except Exception as exc:
        rep.damage(0, f"MF4 data damaged ({type(exc).__name__}: {exc})", stop=True)
    finally:
        reader.stop()


def _blf_frames(p: Path, rep: LogReadReport) -> Iterator[can.Message]:
    damage = blf_damage(p)
    # a file cut short (a killed logger): the zlib stream of its last container is whole up
    # to the cut, so python-can's partial decompression of it is exact
    cut = damage is not None and damage[1] == BLF_CUT
    raw = cast("IO[bytes]", gzip.open(p, "rb") if p.suffix.lower() == ".gz"  # noqa: SIM115
               else p.open("rb"))
    blf = BlfCounting(raw)  # closed by the reader
    try:
        with GuardedBLFReader(blf) as reader:  # type: ignore[arg-type]
            for msg in reader:
                if damage is not None and blf.obj_start >= damage[0] and not cut:
                    break  # frames from the damaged object on would be invented
                rep.frames += 1
                yield msg
    except Exception as exc:  # python-can's BLFParseError, struct.error, zlib ...
        if damage is None:
            damage = (blf.obj_start, f"{type(exc).__name__}: {exc}")
    if damage is not None:
        rep.damage(damage[0], damage[1], stop=True)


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
    if not scan.complete:
        rep.damage(scan.offset, scan.error or "damaged", stop=True)


def open_writer(path: str | Path, *, name: str | Path | None = None) -> Any:
    """A python-can writer (a context manager with ``on_message_received``) for ``path``.

    Parameters
    ----------
    path
        The file to write; its extension picks the format (``.asc.gz`` etc. gzipped).
    name
        The file name a header should carry when ``path`` is a temporary name for it (the
        TRC header names its file).
    """
    fmt = log_format(path, write=True)
    base = base_format(fmt)
    if base == ".mf4":
        from can.io.mf4 import MF4Writer

        return MF4Writer(str(path))
    cls = WRITERS[base]
    # NAME.asc.gz: a gzip text stream, as python-can's Logger writes it (the writer closes it)
    target = gzip.open(path, "wt", encoding="utf-8") if fmt.endswith(".gz") else str(path)  # noqa: SIM115
    writer = cls(target)
    if base == ".trc":
        shown = Path(name if name is not None else path)
        writer.filepath = str(shown.absolute())
    return writer


def write_frames(path: str | Path, frames: Iterable[can.Message], *,
                 name: str | Path | None = None) -> int:
    """Write ``frames`` to ``path`` in the format of its extension; returns the count written.

    The writer drops what its format cannot hold (see the module table); the file is closed
    on every exit path. ``name``: see :func:`open_writer`.
    """
    n = 0
    with open_writer(path, name=name) as writer:
        for msg in frames:
            writer.on_message_received(msg)
            n += 1
    return n


def unsupported(fmt: str, msg: can.Message) -> str | None:
    """Why format ``fmt`` cannot hold ``msg`` (``"fd"``, ``"remote"``, ``"error"``, or
    ``"channel"``: MF4 numbers bus channels 0..255), or None."""
    base = base_format(fmt)
    if base == ".mf4":
        ch = can.util.channel2int(msg.channel)
        if ch is not None and not 0 <= ch <= 255:
            return "channel"
    keeps = KEEPS[base]
    for kind, flag in (
        ("fd", msg.is_fd),
        ("remote", msg.is_remote_frame),
        ("error", msg.is_error_frame),
    ):
        if flag and kind not in keeps:
            return kind
    return None
