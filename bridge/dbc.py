"""Loading ``dbc/suspension.dbc`` and looking messages up.

The DBC is the one source of truth for every frame. Besides the usual attributes it defines

- ``GenMsgCycleTime`` (ms, 0 for event messages),
- ``E2EDataID``: the 16-bit data ID that enters every frame's E2E CRC (see :mod:`bridge.e2e`),
- ``BenchBus``: ``classic``, ``fd`` or ``both``: which bus profile a message belongs to. The
  classic profile has the IMU_*, ACT_*, POST_* and PLANT_Status frames; the CAN FD profile
  replaces them by one 64-byte frame per direction (PLANT_FD, CTRL_FD);
- ``BenchAuth``: how a frame is authenticated (:mod:`bridge.auth`): ``none``, ``mac`` (a MAC in
  its last bytes), ``tag`` (a MAC in the sender's next ``AUTH_*`` frame) or ``auth`` (an
  ``AUTH_*`` frame itself).

Parsing is cantools' job; this module only gathers per-message facts once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

DEFAULT_DBC = Path(__file__).resolve().parents[1] / "dbc" / "suspension.dbc"
E2E_SIGNALS = ("CRC", "Counter")
PROFILES = ("classic", "fd")
_BENCH_BUS_CHOICES = ("classic", "fd", "both")
_BENCH_AUTH_CHOICES = ("none", "mac", "tag", "auth")


@dataclass(frozen=True)
class MessageSpec:
    """Facts about one DBC message, gathered once.

    Attributes
    ----------
    name, frame_id, is_extended_id, length (bytes), is_fd
        As in the DBC.
    cycle_time_s : float | None
        ``GenMsgCycleTime`` in seconds; None for an event message.
    senders, receivers : tuple of str
        Nodes that may send it (``BO_`` and ``BO_TX_BU_``) and that receive any of its signals.
    data_id : int
        The E2E data ID.
    bench_bus : str
        ``classic``, ``fd`` or ``both``.
    bench_auth : str
        ``none``, ``mac``, ``tag`` or ``auth`` (:mod:`bridge.auth`).
    signal_names : tuple of str
        Signals a user passes to encode (everything but ``CRC`` and ``Counter``).
    message : cantools Message
    """

    name: str
    frame_id: int
    is_extended_id: bool
    length: int
    is_fd: bool
    cycle_time_s: float | None
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    data_id: int
    bench_bus: str
    signal_names: tuple[str, ...]
    comment: str
    message: Message
    bench_auth: str = "none"


def _attribute(message: Message, name: str, default: object) -> object:
    attrs = message.dbc.attributes if message.dbc is not None else {}
    return attrs[name].value if name in attrs else default


def _choice(message: Message, name: str, choices: tuple[str, ...]) -> str:
    """Message attribute ``name``, an enumeration of ``choices`` (first: the default)."""
    value = _attribute(message, name, choices[0])
    if isinstance(value, int):
        value = choices[value]
    if value not in choices:
        raise ValueError(f"DBC message {message.name}: {name} {value!r} is not one of {choices}")
    return str(value)


def _bench_bus(message: Message) -> str:
    return _choice(message, "BenchBus", _BENCH_BUS_CHOICES)


def _bench_auth(message: Message) -> str:
    return _choice(message, "BenchAuth", _BENCH_AUTH_CHOICES)


def _check_e2e_layout(message: Message) -> None:
    expected = {"CRC": (0, 8), "Counter": (8, 4)}
    for sig_name, (start, length) in expected.items():
        try:
            sig = message.get_signal_by_name(sig_name)
        except KeyError:
            raise ValueError(
                f"DBC message {message.name}: no {sig_name} signal;"
                " every frame needs CRC 0|8 and Counter 8|4"
            ) from None
        if (sig.start, sig.length, sig.byte_order) != (start, length, "little_endian"):
            raise ValueError(
                f"DBC message {message.name}: {sig_name} is {sig.start}|{sig.length}"
                f" {sig.byte_order};"
                f" expected {start}|{length} little endian"
            )


def spec_of(message: Message) -> MessageSpec:
    """Gather a :class:`MessageSpec` from a cantools message (checks the E2E layout)."""
    _check_e2e_layout(message)
    receivers = sorted({r for s in message.signals for r in s.receivers})
    cycle = message.cycle_time
    data_id = _attribute(message, "E2EDataID", None)
    if not isinstance(data_id, int):
        raise ValueError(f"DBC message {message.name}: missing integer E2EDataID attribute")
    return MessageSpec(
        name=message.name,
        frame_id=message.frame_id,
        is_extended_id=message.is_extended_frame,
        length=message.length,
        is_fd=message.is_fd,
        cycle_time_s=cycle / 1000.0 if cycle else None,
        senders=tuple(message.senders),
        receivers=tuple(receivers),
        data_id=data_id,
        bench_bus=_bench_bus(message),
        signal_names=tuple(s.name for s in message.signals if s.name not in E2E_SIGNALS),
        comment=message.comment or "",
        message=message,
        bench_auth=_bench_auth(message),
    )


@lru_cache(maxsize=8)
def _load(path: Path) -> Database:
    db = cantools.database.load_file(str(path), strict=True)
    if not isinstance(db, Database):
        raise ValueError(f"{path}: not a CAN database")
    return db


def load_database(path: Path | str | None = None) -> Database:
    """Load (and cache) a DBC file; ``None`` is ``dbc/suspension.dbc``.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If cantools cannot parse it (the message names the file).
    """
    p = Path(path) if path is not None else DEFAULT_DBC
    p = p.resolve()
    if not p.is_file():
        raise FileNotFoundError(f"DBC file {p} not found")
    try:
        return _load(p)
    except (cantools.database.UnsupportedDatabaseFormatError, cantools.database.Error) as exc:
        raise ValueError(f"DBC file {p} could not be parsed: {exc}") from exc


def load_specs(path: Path | str | None = None, *, fd: bool = False) -> dict[str, MessageSpec]:
    """The messages of one bus profile, by name, in frame-ID order.

    Parameters
    ----------
    path : path or None
        DBC file; None for the project's.
    fd : bool
        False for the classic CAN profile, True for the CAN FD one.
    """
    profile = "fd" if fd else "classic"
    specs = [spec_of(m) for m in load_database(path).messages]
    chosen = [s for s in specs if s.bench_bus in (profile, "both")]
    chosen.sort(key=lambda s: (s.is_extended_id, s.frame_id))
    return {s.name: s for s in chosen}


def message_by_name(name: str, path: Path | str | None = None) -> Message:
    """The cantools message called ``name`` (ValueError listing the known names otherwise)."""
    db = load_database(path)
    try:
        return db.get_message_by_name(name)
    except KeyError:
        names = sorted(m.name for m in db.messages)
        raise ValueError(f"unknown CAN message {name!r}: expected one of {names}") from None


def message_by_id(frame_id: int, path: Path | str | None = None) -> Message | None:
    """The cantools message with ``frame_id``, or None."""
    try:
        return load_database(path).get_message_by_frame_id(frame_id)
    except KeyError:
        return None


SignalDecoder = Callable[[bytes | bytearray], dict[str, float]]


def signal_decoder(message: Message) -> SignalDecoder:
    """A function ``data -> {signal: physical value}`` equal to cantools' for ``message``.

    cantools' ``Message.decode(data, decode_choices=False, scaling=True)`` is used as it is for
    multiplexed messages and for big-endian or float signals. For the usual case (plain
    little-endian integer signals, every frame of ``dbc/suspension.dbc`` but PLANT_Result) this
    returns a specialised decoder, about twice as fast: the payload read as one little-endian
    integer, each signal shifted out, sign-extended and scaled with the same ``raw * scale +
    offset`` as cantools (so results are identical; the tests check it on random payloads).
    """
    plain = not message.is_multiplexed() and all(
        s.byte_order == "little_endian" and not s.is_float for s in message.signals
    )
    if not plain:
        cantools_decode = message.decode

        def decode_with_cantools(data: bytes | bytearray) -> dict[str, float]:
            return cantools_decode(bytes(data), False, True)  # type: ignore[return-value]

        return decode_with_cantools
    fields = tuple(
        (
            s.name,
            s.start,
            (1 << s.length) - 1,
            (1 << (s.length - 1)) if s.is_signed else 0,
            1 << s.length,
            s.scale,
            s.offset,
        )
        for s in message.signals
    )
    from_bytes = int.from_bytes

    def decode_plain(data: bytes | bytearray) -> dict[str, float]:
        v = from_bytes(data, "little")
        out = {}
        for name, shift, mask, sign, full, scale, offset in fields:
            r = (v >> shift) & mask
            if r & sign:
                r -= full
            out[name] = r * scale + offset
        return out

    return decode_plain
