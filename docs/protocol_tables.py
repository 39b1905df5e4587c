"""A mkdocs hook for the docs build: the protocol's enum members as tables, from the DBC.

``<!-- protocol-tables -->`` on a page becomes one table per :mod:`bridge.protocol` enum,
made at build time from the enums themselves, so the reference lists every code without a
second copy of it (griffe reads the module's source, where the members do not appear).
"""

from __future__ import annotations

from typing import Any

MARK = "<!-- protocol-tables -->"


def tables() -> str:
    """Markdown: a heading and a name / value table per enum."""
    from bridge import protocol

    out = []
    for name in ("FrameId", "Phase", "PlantMode", "BenchCommand", "ControllerMode",
                 "ActuatorMode", "RoadId"):
        enum = getattr(protocol, name)
        fmt = "0x{:03X}" if name == "FrameId" else "{}"
        rows = [f"| `{m.name}` | {fmt.format(m.value)} |" for m in enum]
        out += [f"### `{name}`", "", "| member | value |", "|---|---:|", *rows, ""]
    return "\n".join(out)


def on_page_markdown(markdown: str, **kwargs: Any) -> str:
    """Replace the mark with the tables."""
    return markdown.replace(MARK, tables()) if MARK in markdown else markdown
