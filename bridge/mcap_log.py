"""MCAP logger for one bench node: raw CAN frames, decoded signals, events, truth and attachments.

One :class:`McapLogger` writes one MCAP file through the ``mcap`` package's
:class:`mcap.writer.Writer` (JSON messages with ``jsonschema`` schemas generated from the DBC, so
Foxglove plots every field); this module adds the topic layout (``/can/frames``,
``/can/decoded/<Message>``, ``/events``, records and rows: docs/bridge-logging.md), thread
safety, crash safety and the live view (``live``: :class:`bridge.foxglove_live.LiveServer`).

Crash safety: with ``flush_interval`` set, the open chunk is written and the file flushed once its
oldest data is ``0.75 * flush_interval`` old, by the logging thread at its next message or by a
background thread once the logger has been quiet for ``flush_interval / 4`` (one thread writes
chunks while messages flow: glibc's heap stays compact). A writer killed by SIGKILL loses at
most ~``1.25 * flush_interval`` s; its file has no summary or footer
(:func:`bridge.logs.read_mcap_tolerant` reads it). :meth:`McapLogger.close` is idempotent and
registered with :mod:`atexit`.
"""

from __future__ import annotations

import atexit
import json
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import can
from mcap.writer import CompressionType, Writer

from bridge.mcap_decode import Decoder, cantools_decoder
from bridge.mcap_events import EVENT_SCHEMA, event_record
from bridge.mcap_records import (
    DECODED_PREFIX,
    EVENTS_TOPIC,
    FRAME_SCHEMA,
    FRAMES_TOPIC,
    PROFILE,
    _numeric_schema,
    dbc_message_schema,
    frame_record_json,
    record_json,
)


class McapLogger(can.Listener):
    """Write one node's CAN traffic and bench data to an MCAP file.

    Parameters
    ----------
    path
        Output file (overwritten).
    db
        Optional cantools ``Database``: frames are decoded to ``/can/decoded/<name>`` and the
        schemas come from it.
    decoder
        Optional :data:`Decoder` (e.g. the bridge codec); wins over ``db`` for decoding, ``db``
        still provides schemas where it knows the message.
    flush_interval
        Seconds [s] of data the file may hold back; ``None`` turns crash safety off (chunks are
        written only when full or at close).
    chunk_size
        Chunk size [bytes] before a chunk is closed regardless of time.
    compression
        ``"zstd"``, ``"lz4"`` or ``"none"``.
    node
        The node's name, the ``name`` of its ``/events`` Log messages.
    live
        Optional live server (:class:`bridge.foxglove_live.LiveServer`): serves what is written.
    """

    def __init__(
        self,
        path: str | Path | IO[bytes],
        db: Any = None,
        decoder: Decoder | None = None,
        *,
        flush_interval: float | None = 0.5,
        chunk_size: int = 256 * 1024,
        compression: str = "zstd",
        node: str = "",
        live: Any = None,
    ) -> None:
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}.get(
            compression, CompressionType.NONE
        )
        if compression not in ("zstd", "lz4", "none"):
            raise ValueError(f"compression {compression!r}: expected 'zstd', 'lz4' or 'none'")
        if flush_interval is not None and not flush_interval > 0:
            raise ValueError(f"flush_interval {flush_interval!r}: expected > 0 s or None")
        if isinstance(path, str | Path):
            self._file: IO[bytes] = Path(path).open("wb")  # noqa: SIM115 (closed in close())
            self._owns_file = True
        else:
            self._file = path
            self._owns_file = False
        writer = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._writer = writer if live is None else live.tee(writer)
        self._node = str(node)
        self._rows: dict[str, tuple[int, tuple[str, ...]]] = {}
        self._writer.start(profile=PROFILE, library="suspension-bench bridge.mcap_log")
        self._lock = threading.Lock()
        self._closed = False
        self._db = db
        self._decoder = decoder if decoder is not None else (
            cantools_decoder(db) if db is not None else None
        )
        self._channels: dict[str, int] = {}
        self._frames_ch = self._channel(FRAMES_TOPIC, FRAME_SCHEMA)
        self._events_ch = self._channel(EVENTS_TOPIC, EVENT_SCHEMA)
        self._dirty_since: float | None = None
        self._last_write = 0.0  # monotonic time of the last message
        self.frames = 0
        self.busy_flushes = 0  # chunks written by the thread that logs
        self.idle_flushes = 0  # chunks written by the background thread (a quiet logger)
        self._flush_interval = flush_interval
        self._flush_due = None if flush_interval is None else 0.75 * flush_interval
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if flush_interval is not None:
            self._thread = threading.Thread(
                target=self._flush_loop, name="mcap-flush", daemon=True
            )
            self._thread.start()
        atexit.register(self.close)

    # -- plumbing -------------------------------------------------------------------------
    def _channel(self, topic: str, schema: Mapping[str, Any]) -> int:
        ch = self._channels.get(topic)
        if ch is None:
            sid = self._writer.register_schema(
                name=str(schema.get("title", topic)),
                encoding="jsonschema",
                data=json.dumps(schema).encode(),
            )
            ch = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            self._channels[topic] = ch
        return ch

    def _write(self, channel: int, t_ns: int, rec: Mapping[str, Any]) -> None:
        """Add one message; the caller holds the lock."""
        self._write_bytes(channel, t_ns, record_json(rec))

    def _write_bytes(self, channel: int, t_ns: int, data: bytes) -> None:
        """Add one message of encoded JSON; the caller holds the lock."""
        self._writer.add_message(channel_id=channel, log_time=t_ns, publish_time=t_ns, data=data)
        self._written()

    def _written(self) -> None:
        """After a write: write the open chunk here once its oldest data is due (the lock is
        held)."""
        now = self._last_write = time.monotonic()
        since = self._dirty_since
        if since is None:
            self._dirty_since = now
        elif self._flush_due is not None and now - since >= self._flush_due:
            self._writer.flush()  # here, not in the flush thread (the module docstring)
            self._dirty_since = None
            self.busy_flushes += 1

    def _flush_loop(self) -> None:
        assert self._flush_interval is not None
        tick = self._flush_interval / 4
        while not self._stop.wait(tick) and not self._closed:
            self.poll_flush()

    def poll_flush(self) -> bool:
        """Write the open chunk if its oldest data is ``0.75 * flush_interval`` old and nothing
        was logged for ``flush_interval / 4``; True if it did. For a quiet logger (a busy one
        flushes as it logs): the background thread calls this every ``flush_interval / 4``.
        """
        if self._flush_due is None or self._flush_interval is None:
            return False
        with self._lock:
            since, now = self._dirty_since, time.monotonic()
            if (self._closed or since is None or now - since < self._flush_due
                    or now - self._last_write < self._flush_interval / 4):
                return False
            self._writer.flush()
            self._dirty_since = None
            self.idle_flushes += 1
            return True

    def flush(self) -> None:
        """Write the open chunk and flush the file now."""
        with self._lock:
            if not self._closed:
                self._writer.flush()
                self._dirty_since = None

    # -- frames ---------------------------------------------------------------------------
    def log_frame(self, msg: can.Message, direction: str, verdict: str | None = None) -> None:
        """Log one frame (``direction`` ``"rx"`` or ``"tx"``) and, with a decoder, its signals.

        ``verdict`` overrides the decoder's E2E verdict.
        """
        name: str | None = None
        signals: dict[str, float] = {}
        v = ""
        if self._decoder is not None:
            name, signals, v = self._decoder(msg)
        if verdict is not None:
            v = verdict
        t_ns, data = frame_record_json(msg, direction, v)
        with self._lock:
            if self._closed:
                return
            self._write_bytes(self._frames_ch, t_ns, data)
            self.frames += 1
            if name is not None and signals:
                ch = self._decoded_channel(name, signals)
                self._write(ch, t_ns, signals)

    def log_frame_records(self, records: Sequence[tuple[int, bytes]]) -> None:
        """Log frames whose ``/can/frames`` records are already encoded, ``(t_ns, JSON)`` each
        (:func:`bridge.mcap_records.frame_json`): the writer process's hot path, one lock and
        one flush check for a batch. Nothing is decoded.
        """
        with self._lock:
            if self._closed:
                return
            add, ch = self._writer.add_message, self._frames_ch
            for t_ns, data in records:
                add(channel_id=ch, log_time=t_ns, publish_time=t_ns, data=data)
            self.frames += len(records)
            if records:
                self._written()

    def log_decoded_frame_records(
            self, records: Sequence[tuple[int, bytes, str | None, Mapping[str, float] | None]]
    ) -> None:
        """As :meth:`log_frame_records`, each frame with its decoded signals, ``(t_ns, JSON,
        message name or None, {signal: value} or None)``: written to
        ``/can/decoded/<name>`` right after the frame, at the same time."""
        with self._lock:
            if self._closed:
                return
            add, ch = self._writer.add_message, self._frames_ch
            for t_ns, data, name, signals in records:
                add(channel_id=ch, log_time=t_ns, publish_time=t_ns, data=data)
                if name is not None and signals:
                    add(channel_id=self._decoded_channel(name, signals), log_time=t_ns,
                        publish_time=t_ns, data=record_json(signals))
            self.frames += len(records)
            if records:
                self._written()

    def _decoded_channel(self, name: str, signals: Mapping[str, float]) -> int:
        topic = DECODED_PREFIX + name
        if topic in self._channels:
            return self._channels[topic]
        schema: dict[str, Any] | None = None
        if self._db is not None:
            try:
                schema = dbc_message_schema(self._db.get_message_by_name(name))
            except KeyError:
                schema = None
        if schema is None:
            schema = _numeric_schema(f"suspension_bench.decoded.{name}", signals)
        return self._channel(topic, schema)

    def on_message_received(self, msg: can.Message) -> None:
        """python-can :class:`can.Listener` hook: log a received frame."""
        self.log_frame(msg, "rx")

    def log_tx(self, msg: can.Message) -> None:
        """Log a frame this node sent."""
        self.log_frame(msg, "tx")

    # -- other data -----------------------------------------------------------------------
    def log_event(self, kind: str, t_ns: int | None = None, *, level: int | str | None = None,
                  **fields: Any) -> None:
        """Log an event (phase change, fault, config) on ``/events``; fields must be JSON-able.

        ``level``: ``foxglove.LogLevel`` (0..5 or a name); None chooses from the kind
        (:func:`bridge.mcap_events.event_level`).
        """
        t = time.time_ns() if t_ns is None else int(t_ns)
        rec = event_record(kind, t, fields, self._node, level)
        with self._lock:
            if not self._closed:
                self._write(self._events_ch, t, rec)

    def log_record(self, topic: str, fields: Mapping[str, float | list[float]], t_ns: int) -> None:
        """Log numeric ``fields`` on ``topic`` at ``t_ns`` [ns]; the schema is made on first use."""
        if not topic.startswith("/") or topic in (FRAMES_TOPIC, EVENTS_TOPIC):
            raise ValueError(f"topic {topic!r}: expected '/name' not used by the CAN log")
        rec = {k: (list(v) if isinstance(v, list | tuple) else float(v)) for k, v in fields.items()}
        with self._lock:
            if self._closed:
                return
            ch = self._channels.get(topic)
            if ch is None:
                ch = self._channel(topic, _numeric_schema(f"suspension_bench{topic}", rec))
            self._write(ch, int(t_ns), rec)

    def declare_row(self, topic: str, names: Sequence[str], schema: Mapping[str, Any]) -> None:
        """Declare ``topic`` for :meth:`log_row`: the field ``names`` of its values, in order,
        and its JSON ``schema`` (the channel is registered now). Declaring again replaces it."""
        if not topic.startswith("/") or topic in (FRAMES_TOPIC, EVENTS_TOPIC):
            raise ValueError(f"topic {topic!r}: expected '/name' not used by the CAN log")
        names = tuple(str(n) for n in names)
        if len(set(names)) != len(names):
            raise ValueError(f"declare_row {topic}: field names repeat")
        with self._lock:
            if not self._closed:
                self._channels.pop(topic, None)
                self._rows[topic] = (self._channel(topic, schema), names)

    def log_row(self, topic: str, values: Sequence[Any], t_ns: int) -> None:
        """Log one message of a declared topic: ``values`` (numbers, in the declared order)
        become the named fields. The plant's truth record, one a tick."""
        with self._lock:
            if self._closed:
                return
            try:
                ch, names = self._rows[topic]
            except KeyError:
                raise ValueError(f"log_row {topic}: not declared (declare_row first)") from None
            if len(values) != len(names):
                raise ValueError(f"log_row {topic}: {len(values)} values, expected "
                                 f"{len(names)}")
            self._write(ch, int(t_ns), dict(zip(names, values, strict=True)))

    def attach(self, name: str, data: bytes, media_type: str) -> None:
        """Store a file (the DBC, a config, an identified model) as an MCAP attachment."""
        now = time.time_ns()
        with self._lock:
            if not self._closed:
                self._writer.add_attachment(now, now, name, media_type, bytes(data))
                self._file.flush()

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Store a string-to-string metadata record."""
        with self._lock:
            if not self._closed:
                self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
                self._file.flush()

    # -- lifetime -------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Finish the file (summary, footer) and close it; safe to call more than once."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            try:
                self._writer.finish()
                self._file.flush()
            finally:
                if self._owns_file:
                    self._file.close()
        atexit.unregister(self.close)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)

    def stop(self) -> None:
        """python-can listener name for :meth:`close`."""
        self.close()

    def file_size(self) -> int:
        """Bytes written so far (what python-can's rotating loggers ask)."""
        with self._lock:
            return self._file.tell() if not self._closed else 0

    def __enter__(self) -> McapLogger:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
