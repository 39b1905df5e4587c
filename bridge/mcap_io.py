"""python-can reader/writer plugins for the bench's MCAP files, and the tolerant MCAP scan.

Registered in ``pyproject.toml`` under python-can's entry-point groups ``can.io.message_writer``
and ``can.io.message_reader`` (key ``".mcap"``), so ``can.Logger("x.mcap")``,
``can.LogReader("x.mcap")``, ``python -m can.logger -f x.mcap`` and ``python -m can.player x.mcap``
use them.

Reading goes through :class:`mcap.stream_reader.StreamReader` record by record in file order
(which is the order frames were logged), with chunks broken up here so the byte offset of the
last good record is known. A file cut short (a killed writer) or damaged yields everything before
the damage; :class:`McapScan` says where it stopped. Only this scan loop is hand-written: the
record parsing is the ``mcap`` package's.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import can
from can.io.generic import MessageReader, MessageWriter
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from bridge.mcap_log import McapLogger
from bridge.mcap_records import FRAMES_TOPIC, check_frame_record, record_to_frame


class CountingReader:
    """A read-only byte stream that counts the bytes handed out (a scan's offset)."""

    def __init__(self, raw: IO[bytes]) -> None:
        self._raw = raw
        self.count = 0

    def close(self) -> None:
        self._raw.close()

    @property
    def closed(self) -> bool:
        return self._raw.closed

    def read(self, n: int = -1) -> bytes:
        data = self._raw.read(n)
        self.count += len(data)
        return data


@dataclass
class McapScan:
    """What a sequential MCAP scan found and where it stopped.

    ``offset`` is the byte offset just after the last record read whole; ``error`` is ``None``
    when the file ended with its footer and magic (``complete``).
    """

    complete: bool = False
    offset: int = 0
    error: str | None = None
    messages: int = 0
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    attachments: list[Attachment] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)


def scan_mcap(stream: IO[bytes], scan: McapScan) -> Iterator[tuple[Channel, Message]]:
    """Yield ``(channel, message)`` in file order until the end or the first damage.

    Fills ``scan`` as it goes; never raises on a truncated or damaged file (the error text and
    offset are in ``scan``).
    """
    counting = CountingReader(stream)
    reader = StreamReader(counting, emit_chunks=True, validate_crcs=True)  # type: ignore[arg-type]
    records = reader.records
    while True:
        try:
            record = next(records)
            inner: list[Any] = (
                breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            )
        except StopIteration:
            scan.complete = True
            scan.offset = counting.count
            return
        except Exception as exc:  # the mcap package raises struct/EndOfFile/CRC/zstd errors
            scan.error = f"{type(exc).__name__}: {exc}"
            if type(exc).__name__ == "EndOfFile" or isinstance(exc, struct.error):
                scan.error = "file ends inside a record (truncated)" + (
                    f": {exc}" if str(exc) else "")
            return
        for rec in inner:
            if isinstance(rec, Schema):
                scan.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                scan.channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = scan.channels.get(rec.channel_id)
                if ch is not None:
                    scan.messages += 1
                    yield ch, rec
            elif isinstance(rec, Attachment):
                scan.attachments.append(rec)
            elif isinstance(rec, Metadata):
                scan.metadata.append(rec)
            elif isinstance(rec, DataEnd | Footer):
                pass
        scan.offset = counting.count


#: ``/can/frames`` fields: JSON types allowed (bool is excluded from the integers).
_RECORD_TYPES: dict[str, tuple[type, ...]] = {
    "t_ns": (int,), "id": (int,), "dlc": (int,), "data": (str,), "direction": (str,),
    "extended": (bool,), "fd": (bool,), "remote": (bool,), "error": (bool,),
    "brs": (bool,), "esi": (bool,), "channel": (int, str, type(None)),
}
_RECORD_OPTIONAL = {"brs", "esi", "channel"}


def parse_frame_record(data: bytes) -> can.Message:
    """A ``/can/frames`` message payload as a well-formed :class:`can.Message`.

    The ranges are those of :func:`bridge.mcap_records.check_frame_record`: whatever the
    writer takes from python-can reads back (an error frame's id with SocketCAN's flag bits,
    BLF's dlc byte).

    Raises
    ------
    ValueError
        The payload is not JSON, not an object, misses a field or has one of the wrong type or
        out of range (found by ``tests/fuzz/test_fuzz_mcap.py``: such records used to leak
        ``KeyError``/``TypeError`` or yield frames with ``None`` ids).
    """
    rec = json.loads(data)  # JSONDecodeError and UnicodeDecodeError are ValueErrors
    if not isinstance(rec, dict):
        kind = {list: "array", str: "string", bool: "boolean", type(None): "null"}.get(
            type(rec), "number")
        raise ValueError(f"frame record is a JSON {kind}: expected an object")
    for key, types in _RECORD_TYPES.items():
        if key not in rec:
            if key in _RECORD_OPTIONAL:
                continue
            raise ValueError(f"frame record has no {key!r} field")
        value = rec[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise ValueError(f"frame record field {key!r} = {value!r:.40}: expected "
                             + " or ".join(t.__name__ for t in types))
    check_frame_record(rec)
    return record_to_frame(rec)


def iter_mcap_frames(stream: IO[bytes], scan: McapScan) -> Iterator[can.Message]:
    """The ``/can/frames`` messages of a bench MCAP as :class:`can.Message`, in file order.

    A malformed record raises ``ValueError`` (:func:`parse_frame_record`).
    """
    for ch, msg in scan_mcap(stream, scan):
        if ch.topic == FRAMES_TOPIC:
            yield parse_frame_record(msg.data)


def iter_mcap_records(stream: IO[bytes],
                      scan: McapScan) -> Iterator[tuple[can.Message | None, str | None]]:
    """``(frame, None)`` for each good ``/can/frames`` record, ``(None, why)`` for a damaged
    one, in file order (the read goes on after a damaged record)."""
    for ch, msg in scan_mcap(stream, scan):
        if ch.topic == FRAMES_TOPIC:
            try:
                yield parse_frame_record(msg.data), None
            except ValueError as exc:
                yield None, str(exc)


class McapCanWriter(MessageWriter):
    """python-can writer plugin: ``can.Logger("x.mcap")`` logs frames to ``/can/frames``.

    Direction follows ``msg.is_rx``. Extra keyword arguments from ``can.logger`` (``append``,
    ...) are accepted; ``append`` is refused because an MCAP file cannot be appended to.
    """

    def __init__(self, file: Any, **kwargs: Any) -> None:
        if kwargs.get("append"):
            raise ValueError("MCAP files cannot be appended to: choose a new file")
        flush = kwargs.get("flush_interval", 0.5)
        self._log = McapLogger(file, flush_interval=flush)

    def on_message_received(self, msg: can.Message) -> None:
        self._log.log_frame(msg, "rx" if msg.is_rx else "tx")

    def file_size(self) -> int:
        """Bytes written so far."""
        return self._log.file_size()

    def stop(self) -> None:
        self._log.close()


class McapCanReader(MessageReader):
    """python-can reader plugin: ``can.LogReader("x.mcap")`` yields the ``/can/frames`` frames.

    A truncated file yields what is readable; the outcome is in :attr:`scan` after iteration.
    """

    def __init__(self, file: Any, **kwargs: Any) -> None:
        if isinstance(file, str | Path):
            self._file: IO[bytes] = Path(file).open("rb")  # noqa: SIM115 (closed in stop())
            self._owns = True
        else:
            self._file = file
            self._owns = False
        self.scan = McapScan()

    def __iter__(self) -> Iterator[can.Message]:
        yield from iter_mcap_frames(self._file, self.scan)
        self.stop()

    def stop(self) -> None:
        if self._owns and not self._file.closed:
            self._file.close()
