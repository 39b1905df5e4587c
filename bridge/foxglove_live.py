"""A live view of an MCAP log: the same topics served over the Foxglove WebSocket protocol.

:class:`LiveServer` starts the ``foxglove-sdk`` package's WebSocket server (``foxglove`` module,
an optional dependency: ``pip install 'suspension-bench[foxglove]'``) bound to ``127.0.0.1``
only, and :meth:`LiveServer.tee` wraps an ``mcap`` :class:`~mcap.writer.Writer` so that every
schema, channel and message written to the file is also advertised and sent to the connected
clients (Foxglove: *Open connection*, *Foxglove WebSocket*, ``ws://127.0.0.1:PORT``). The
nodes' logs run it in their writer process (:mod:`bridge.mcap_proc`), so serving costs the
real-time loop nothing. The protocol, the per-client queues and the subscriptions are the
SDK's; this module only maps the MCAP writer's calls onto its channels. A client that connects
late sees the messages from then on (attachments and metadata are not part of the protocol).
"""

from __future__ import annotations

from typing import Any

DEFAULT_PORT = 8765  #: Foxglove's default WebSocket port
HOST = "127.0.0.1"  #: the only address served: nothing leaves the host


def check_port(port: int) -> int:
    """A TCP port 0..65535 (0: any free port) for ``--foxglove``."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"--foxglove port {port!r}: expected 0..65535")
    return port


class LiveServer:
    """A Foxglove WebSocket server on ``127.0.0.1:port`` with its own SDK context.

    Parameters
    ----------
    port : int
        TCP port (0: any free one; :attr:`port` says which).
    name : str
        The server name clients show.
    keep_file : bool
        False: the writers :meth:`tee` wraps write nothing (a live view without a log,
        ``bench monitor --foxglove``: nothing is kept, so nothing grows).

    Raises
    ------
    ImportError
        Without the ``foxglove-sdk`` package.
    RuntimeError
        When the server cannot start (e.g. the port is taken).
    """

    def __init__(self, port: int = DEFAULT_PORT, name: str = "suspension-bench",
                 keep_file: bool = True) -> None:
        import foxglove

        self.keep_file = keep_file
        self._fox = foxglove
        self._context = foxglove.Context()
        self._server = foxglove.start_server(name=name or "suspension-bench", host=HOST,
                                             port=check_port(port), context=self._context)
        self.port: int = int(self._server.port)
        self._closed = False

    def channel(self, topic: str, message_encoding: str, schema: tuple[str, str, bytes] | None
                ) -> Any:
        """Advertise a channel; ``schema`` is ``(name, encoding, data)`` or None."""
        fox_schema = None if schema is None else self._fox.Schema(
            name=schema[0], encoding=schema[1], data=bytes(schema[2]))
        return self._fox.Channel(topic, schema=fox_schema, message_encoding=message_encoding,
                                 context=self._context)

    def tee(self, writer: Any) -> TeeWriter:
        """``writer`` wrapped so that what it writes is also served (see :class:`TeeWriter`);
        with ``keep_file`` False only served."""
        return TeeWriter(writer, self, self.keep_file)

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if not self._closed:
            self._closed = True
            self._server.stop()


class TeeWriter:
    """An ``mcap`` writer that also sends its schemas, channels and messages to a
    :class:`LiveServer`; every other call goes to the writer unchanged. With ``keep_file``
    False nothing goes to the writer (ids are counted here; its other calls do nothing)."""

    def __init__(self, writer: Any, server: LiveServer, keep_file: bool = True) -> None:
        self._writer = writer
        self._server = server
        self._keep = keep_file
        self._schemas: dict[int, tuple[str, str, bytes]] = {}
        self._live: dict[int, Any] = {}  # MCAP channel id -> the SDK's channel core

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = (int(self._writer.register_schema(name=name, encoding=encoding, data=data))
               if self._keep else len(self._schemas) + 1)
        self._schemas[sid] = (name, encoding, bytes(data))
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        cid = (int(self._writer.register_channel(topic=topic, message_encoding=message_encoding,
                                                 schema_id=schema_id, metadata=metadata or {}))
               if self._keep else len(self._live) + 1)
        ch = self._server.channel(topic, message_encoding, self._schemas.get(schema_id))
        self._live[cid] = ch.base  # its ``log(data, log_time)`` takes the encoded bytes
        return cid

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        if self._keep:
            self._writer.add_message(channel_id=channel_id, log_time=log_time, data=data,
                                     publish_time=publish_time, sequence=sequence)
        live = self._live.get(channel_id)
        if live is not None:
            live.log(data, log_time)

    def __getattr__(self, name: str) -> Any:
        if self._keep:
            return getattr(self._writer, name)
        return _ignore

    def finish(self) -> None:
        if self._keep:
            self._writer.finish()


def _ignore(*args: Any, **kwargs: Any) -> None:
    """What a serve-only :class:`TeeWriter` does with the file's other records."""
