"""Every text format that can-utils' ``candump`` prints, as ``candump -l`` lines for python-can.

python-can's :class:`can.io.canutils.CanutilsLogReader` reads ``candump -l`` / ``-L`` files
only. ``candump`` on a terminal prints other layouts: no timestamp, ``-ta`` (absolute seconds),
``-tA`` (local date and time), ``-td`` (delta to the previous frame), ``-tz`` (since the first
frame), each with or without ``-x`` (direction and the FD ``B``/``E`` flags), with ``-a``
(ASCII after the data), and CAN FD lengths printed with two digits (``[12]``). Hand-written
here (no library translates them; cantools' log reader drops the FD flags, direction and error
frames): :func:`to_log_line` rewrites one such line into the ``-l`` line python-can parses, so
every frame is built by python-can's own reader and equals what it reads from the ``-l`` file
of the same traffic. ``-td`` and ``-tz`` times stay as printed (relative, not dated), as
cantools does; a line without a timestamp gets time 0.
"""

from __future__ import annotations

import re
from datetime import datetime

#: ``candump -l`` / ``-L`` line, checked strictly (python-can's reader is lenient: an odd
#: number of hex digits would still give bytes).
LOG_LINE = re.compile(
    r"\s*\(\d+\.\d+\)\s+\S+\s+[0-9A-Fa-f]{1,8}#"
    r"(#[0-9A-Fa-f](?:[0-9A-Fa-f]{2})*|[Rr]\d{0,2}|(?:[0-9A-Fa-f]{2})*)(\s+[RTrt])?\s*")
#: A screen line: optional ``(time)``, interface, optional ``-x`` columns, id, ``[len]``, rest.
SCREEN_LINE = re.compile(
    r"\s*(?:\((?P<ts>[0-9.: -]+)\)\s+)?(?P<chan>\S+)\s+"
    r"(?:(?P<dir>RX|TX)\s+(?P<brs>[B-])\s+(?P<esi>[E-])\s+)?"
    r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})\s+\[(?P<len>\d{1,2})\]"
    r"(?P<rest>\s+remote request|(?:\s+[0-9A-Fa-f]{2})*)(?P<tail>\s+.*)?")
_TAIL = re.compile(r"\s+(ERRORFRAME.*|'.*'|)\s*")
_RELATIVE = re.compile(r"\d+\.\d+")
_DATED = re.compile(r"\d{4}-\d{2}-\d{2} \d{2}:\d{2}:\d{2}\.\d{6}")
_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # candump -c colours


def _seconds(ts: str | None) -> str | None:
    """A screen timestamp as ``s.uuuuuu`` text, or None if it is not one candump prints."""
    if ts is None:
        return "0.000000"
    if _RELATIVE.fullmatch(ts):
        return ts
    if _DATED.fullmatch(ts):  # -tA: local wall-clock time
        dt = datetime.strptime(ts, "%Y-%m-%d %H:%M:%S.%f")
        whole = int(dt.replace(microsecond=0).timestamp())
        return f"{whole}.{dt.microsecond:06d}"
    return None


def to_log_line(text: str) -> str | None:
    """The ``candump -l`` line of one line ``candump`` printed, or None if it is none.

    Parameters
    ----------
    text
        One line of candump output in any of its layouts (see the module docstring); a
        ``-l`` line is returned as it is.

    Returns
    -------
    str or None
        ``"(s.uuuuuu) chan ID#DATA[ R|T]"`` (``ID##F...`` for CAN FD, ``ID#R<len>`` for a
        remote frame), or None when the line is not a frame line of any candump layout.
    """
    line = _ANSI.sub("", text).rstrip("\r\n")
    if LOG_LINE.fullmatch(line):
        return line.strip()
    m = SCREEN_LINE.fullmatch(line)
    if m is None or (m["tail"] and not _TAIL.fullmatch(m["tail"])):
        return None
    ts = _seconds(m["ts"])
    if ts is None:
        return None
    n = int(m["len"])
    fd = len(m["len"]) == 2
    rest = m["rest"].split()
    if rest[:1] == ["remote"]:
        if fd:
            return None  # CAN FD has no remote frames
        data = f"R{n}" if n else "R"
    else:
        if len(rest) != n or n > 64 or (not fd and n > 8):
            return None
        data = "".join(rest).upper()
        if fd:
            flags = (m["brs"] == "B") | (m["esi"] == "E") << 1
            data = f"#{flags:X}{data}"
    direction = {"RX": " R", "TX": " T"}.get(m["dir"] or "", "")
    return f"({ts}) {m['chan']} {m['id'].upper()}#{data}{direction}"


class CandumpTranslator:
    """:func:`to_log_line` over the lines of one candump text, with what lies between frames.

    Calling it on a line returns the ``-l`` line, ``""`` for a line that holds no frame and no
    damage (blank; the tab-indented explanation ``candump -e`` prints under an error frame), or
    None for a damaged line.
    """

    def __init__(self) -> None:
        self._after_error = False

    def __call__(self, text: str) -> str | None:
        if not text.strip():
            return ""
        if self._after_error and text.startswith("\t"):
            return ""
        out = to_log_line(text)
        self._after_error = out is not None and "ERRORFRAME" in text
        return out
