"""How a report is written: a ``Doc`` is a list of blocks (headings, paragraphs, lists,
tables, figures) rendered as Markdown (figures linked by relative path) and as one
self-contained HTML page (figures embedded as base64 PNG, inline CSS, no scripts), with the
escaping each format needs and the way numbers are written in either.

Knows nothing of nadare runs, and imports nothing from nadare.
"""

from __future__ import annotations

import base64
import html
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

CSS = (
    "body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin:.5em 0 1em}"
    "th,td{border:1px solid #bbb;padding:3px 8px;text-align:left;vertical-align:top}"
    "th{background:#eee}figure{margin:1em 0}img{max-width:100%}"
    "figcaption{font-style:italic;color:#555}ul.warn li{color:#a40000}"
)


@dataclass
class Doc:
    """A report as a list of blocks, written both as Markdown and as HTML."""

    title: str
    blocks: list[tuple] = field(default_factory=list)

    def h(self, text: str, level: int = 2) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: list[str], warn: bool = False) -> None:
        if items:
            self.blocks.append(("ul", list(items), warn))

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        if rows:
            self.blocks.append(("table", header, rows))

    def img(self, path: Path, caption: str, base: Path) -> None:
        self.blocks.append(("img", Path(path), caption, Path(base)))

    def markdown(self) -> str:
        lines = [f"# {self.title}", ""]
        for b in self.blocks:
            if b[0] == "h":
                lines += ["#" * b[1] + " " + b[2], ""]
            elif b[0] == "p":
                lines += [b[1], ""]
            elif b[0] == "ul":
                lines += [f"- {i}" for i in b[1]] + [""]
            elif b[0] == "table":
                lines.append("| " + " | ".join(_md_cell(c) for c in b[1]) + " |")
                lines.append("|" + "---|" * len(b[1]))
                lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in b[2]]
                lines.append("")
            elif b[0] == "img":
                rel = relative_link(b[1], b[3])
                lines += [f"![{b[2]}]({rel})", "", f"*{b[2]}*", ""]
        return "\n".join(lines).rstrip() + "\n"

    def html(self) -> str:
        e = html.escape
        parts = [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{e(self.title)}</title>",
            f"<style>{CSS}</style></head><body>",
            f"<h1>{e(self.title)}</h1>",
        ]
        for b in self.blocks:
            if b[0] == "h":
                parts.append(f"<h{b[1]}>{e(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                parts.append(f"<p>{e(b[1])}</p>")
            elif b[0] == "ul":
                items = "".join(f"<li>{e(i)}</li>" for i in b[1])
                parts.append(f'<ul class="warn">{items}</ul>' if b[2] else f"<ul>{items}</ul>")
            elif b[0] == "table":
                head = "".join(f"<th>{e(c)}</th>" for c in b[1])
                body = "".join(
                    "<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in b[2]
                )
                parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
            elif b[0] == "img":
                try:
                    data = base64.b64encode(b[1].read_bytes()).decode("ascii")
                except OSError:
                    parts.append(f"<p>(figure {e(b[1].name)} could not be read)</p>")
                    continue
                parts.append(
                    f'<figure><img alt="{e(b[2])}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{e(b[2])}</figcaption></figure>"
                )
        parts.append("</body></html>")
        return "\n".join(parts) + "\n"

    def write(self, directory: Path) -> tuple[Path, Path]:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        md, page = directory / "report.md", directory / "report.html"
        md.write_text(self.markdown())
        page.write_text(self.html())
        return md, page


def fmt(value, digits: int = 3, unit: str = "") -> str:
    """A number to ``digits`` significant digits with its unit; "–" when unknown."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        text = str(value)
    else:
        try:
            f = float(value)
        except (TypeError, ValueError):
            return str(value)
        if not math.isfinite(f):
            return "–"
        text = f"{f:.{digits}g}"
    return f"{text} {unit}" if unit else text


def fmt_count(value) -> str:
    """A count as a whole number; "–" when unknown."""
    return "–" if value is None else str(int(round(float(value))))


def relative_link(path: Path, base: Path) -> str:
    """``path`` relative to ``base`` (with ../ where it lies outside), '/'-separated."""
    try:
        return Path(path).resolve().relative_to(Path(base).resolve()).as_posix()
    except ValueError:
        return Path(os.path.relpath(Path(path).resolve(), Path(base).resolve())).as_posix()


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")
