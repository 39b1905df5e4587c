"""The report page: one list of blocks written as Markdown and as self-contained HTML.

Blocks are ``("h", level, text)``, ``("p", text)``, ``("table", table)`` (see
:mod:`tools.report.tables`) and ``("fig", path, caption)``. The HTML embeds each PNG as base64
(the PNGs also stay beside it, which the Markdown links). Numbers are formatted here only:
:func:`fmt` is the one formatter both outputs use.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

Block = tuple[Any, ...]


def fmt(v: Any) -> str:
    """A table cell: floats to 4 significant digits (3 decimals when below 10), None as n/a."""
    if v is None:
        return "n/a"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    x = float(v)
    if x != x:
        return "n/a"
    if x in (float("inf"), float("-inf")):
        return "inf" if x > 0 else "-inf"
    if x == 0 or 1e-3 <= abs(x) < 10:
        return f"{x:.3f}"
    if abs(x) < 1e5 and abs(x) >= 10:
        return f"{x:.1f}"
    return f"{x:.4g}"


class Page:
    """Blocks of a report page."""

    def __init__(self, title: str) -> None:
        self.title = title
        self.blocks: list[Block] = []

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def table(self, table: dict[str, Any]) -> None:
        self.blocks.append(("table", table))

    def fig(self, path: Path, caption: str) -> None:
        self.blocks.append(("fig", Path(path), caption))

    # -- writers ----------------------------------------------------------------------------
    def markdown(self, base: Path) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if b[0] == "h":
                out += [f"{'#' * (b[1] + 1)} {b[2]}", ""]
            elif b[0] == "p":
                out += [b[1], ""]
            elif b[0] == "table":
                t = b[1]
                out += [f"**{t['title']}**", "", "| " + " | ".join(t["columns"]) + " |",
                        "|" + "---|" * len(t["columns"])]
                out += ["| " + " | ".join(fmt(c) for c in row) + " |" for row in t["rows"]]
                out += ["", f"_{t['note']}_" if t.get("note") else "", ""]
            elif b[0] == "fig":
                rel = b[1].relative_to(base).as_posix()
                out += [f"![{b[2]}]({rel})", "", f"_{b[2]}_", ""]
        return "\n".join(out)

    def html(self) -> str:
        e = html.escape
        out = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>",
               f"<title>{e(self.title)}</title>", "<style>",
               "body{font-family:sans-serif;max-width:1300px;margin:auto;padding:1em}",
               "table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}",
               "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}",
               "td:first-child,th:first-child{text-align:left}",
               "img{max-width:100%}figcaption{font-style:italic;font-size:0.9em}",
               "</style></head><body>", f"<h1>{e(self.title)}</h1>"]
        for b in self.blocks:
            if b[0] == "h":
                out.append(f"<h{b[1] + 1}>{e(b[2])}</h{b[1] + 1}>")
            elif b[0] == "p":
                out.append(f"<p>{e(b[1])}</p>")
            elif b[0] == "table":
                t = b[1]
                out.append(f"<table><caption><b>{e(t['title'])}</b></caption><tr>"
                           + "".join(f"<th>{e(c)}</th>" for c in t["columns"]) + "</tr>")
                out += ["<tr>" + "".join(f"<td>{e(fmt(c))}</td>" for c in row) + "</tr>"
                        for row in t["rows"]]
                out.append("</table>")
                if t.get("note"):
                    out.append(f"<p><i>{e(t['note'])}</i></p>")
            elif b[0] == "fig":
                data = base64.b64encode(b[1].read_bytes()).decode("ascii")
                out.append(f"<figure><img alt='{e(b[2])}' src='data:image/png;base64,{data}'>"
                           f"<figcaption>{e(b[2])}</figcaption></figure>")
        out.append("</body></html>")
        return "\n".join(out)

    def write(self, out_dir: Path) -> tuple[Path, Path]:
        """Write ``report.md`` and ``report.html`` into ``out_dir``."""
        out_dir.mkdir(parents=True, exist_ok=True)
        md, page = out_dir / "report.md", out_dir / "report.html"
        md.write_text(self.markdown(out_dir), encoding="utf-8")
        page.write_text(self.html(), encoding="utf-8")
        return md, page
