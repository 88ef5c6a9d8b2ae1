"""A report as a list of blocks (heading, paragraph, list, table, image, markdown), rendered
to Markdown and to one self-contained HTML page, so both always say the same thing.

The HTML page has its CSS inline and its pictures embedded as base64 PNG: it opens from a
file with no network. Tables are kept narrow enough for a 1400 px window by their callers
(see :data:`MAX_TABLE_COLUMNS`); cell text wraps.
"""

from __future__ import annotations

import base64
import html
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

# The widest table a report block may hold: beyond this a 1400 px page cuts columns off.
MAX_TABLE_COLUMNS = 10


@dataclass
class Heading:
    level: int
    text: str


@dataclass
class Paragraph:
    text: str  # inline markdown: `code`, **bold**, *italic*


@dataclass
class Bullets:
    items: list[str]


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    align: list[str] = field(default_factory=list)  # "l" | "r" | "c" per column


@dataclass
class Image:
    path: Path  # a PNG, referenced relative to the markdown file, embedded in the HTML page
    caption: str


@dataclass
class Markdown:
    """Markdown from elsewhere (e.g. ``models.md``): copied verbatim, converted for HTML."""

    text: str


Block = Heading | Paragraph | Bullets | Table | Image | Markdown


# --- markdown ---------------------------------------------------------------------------------
def _md_escape_cell(text: str) -> str:
    return text.replace("|", "\\|")


def markdown_table(t: Table) -> str:
    """A pipe table; alignment row from ``t.align``."""
    sep = {"l": "---", "r": "---:", "c": ":---:"}
    align = t.align or ["l"] * len(t.header)
    lines = [
        "| " + " | ".join(_md_escape_cell(h) for h in t.header) + " |",
        "|" + "|".join(sep[a] for a in align) + "|",
    ]
    lines += ["| " + " | ".join(_md_escape_cell(c) for c in r) + " |" for r in t.rows]
    return "\n".join(lines)


def to_markdown(blocks: Sequence[Block], base: Path) -> str:
    """The blocks as markdown; images relative to the folder ``base``."""
    out = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"{'#' * b.level} {b.text}")
        elif isinstance(b, Paragraph):
            out.append(b.text)
        elif isinstance(b, Bullets):
            out.append("\n".join(f"- {i}" for i in b.items))
        elif isinstance(b, Table):
            out.append(markdown_table(b))
        elif isinstance(b, Image):
            rel = os.path.relpath(b.path, base).replace(os.sep, "/")
            out.append(f"![{b.caption}]({rel})\n\n*{b.caption}*")
        elif isinstance(b, Markdown):
            out.append(b.text.strip())
    return "\n\n".join(out) + "\n"


def _split_row(line: str) -> list[str]:
    s = line.strip()
    s = s[1:] if s.startswith("|") else s
    s = s[:-1] if s.endswith("|") and not s.endswith("\\|") else s
    cells = re.split(r"(?<!\\)\|", s)
    return [c.strip().replace("\\|", "|") for c in cells]


def _alignment(cell: str) -> str:
    if cell.startswith(":") and cell.endswith(":"):
        return "c"
    return "r" if cell.endswith(":") else "l"


def _parse_table(lines: list[str]) -> Table:
    rows = [_split_row(line) for line in lines]
    align = []
    if len(rows) > 1 and all(re.fullmatch(r":?-+:?", c) for c in rows[1]):
        align = [_alignment(c) for c in rows.pop(1)]
    return Table(rows[0], rows[1:], align)


_BULLET = re.compile(r"^\s*[-*]\s+")
_BLOCK_START = re.compile(r"^(#{1,6}\s|\s*\||\s*[-*]\s)")


def parse_markdown(text: str) -> list[Block]:
    """The subset of markdown ``models.md`` uses: headings, paragraphs, lists, pipe tables."""
    blocks: list[Block] = []
    lines = text.splitlines()
    i = 0

    def take(pred) -> list[str]:
        nonlocal i
        start = i
        while i < len(lines) and pred(lines[i]):
            i += 1
        return lines[start:i]

    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            i += 1
        elif m := re.match(r"^(#{1,6})\s+(.*)$", line):
            blocks.append(Heading(len(m.group(1)), m.group(2).strip()))
            i += 1
        elif line.lstrip().startswith("|"):
            blocks.append(_parse_table(take(lambda s: s.lstrip().startswith("|"))))
        elif _BULLET.match(line):
            items = take(lambda s: bool(_BULLET.match(s)))
            blocks.append(Bullets([_BULLET.sub("", s).strip() for s in items]))
        else:
            i += 1
            para = [line, *take(lambda s: bool(s.strip()) and not _BLOCK_START.match(s))]
            blocks.append(Paragraph(" ".join(s.strip() for s in para)))
    return blocks


# --- html -------------------------------------------------------------------------------------
def inline_html(text: str) -> str:
    """Inline markdown (`code`, **bold**, *italic*) as escaped HTML."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for p in parts:
        if len(p) >= 2 and p.startswith("`") and p.endswith("`"):
            out.append(f"<code>{html.escape(p[1:-1])}</code>")
            continue
        p = html.escape(p, quote=False)
        p = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", p)
        p = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", p)
        out.append(p)
    return "".join(out)


_STATUS_CLASS = {"PASS": "pass", "MISS": "miss"}
_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1360px; padding: 0 1em;
       color: #222; line-height: 1.4; }
h1 { margin-bottom: 0.2em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
h3 { margin: 1.2em 0 0.3em; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 0.85em; max-width: 100%; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.5em; vertical-align: top; }
th { background: #f0f0f0; text-align: left; }
td.r { text-align: right; } td.c { text-align: center; }
tr:nth-child(even) td { background: #fafafa; }
td.pass { background: #d9f2d9 !important; font-weight: bold; text-align: center; }
td.miss { background: #f8d7d7 !important; font-weight: bold; text-align: center; }
span.ci { color: #666; font-size: 0.9em; white-space: nowrap; }
span.ref { display: block; color: #2a5db0; font-size: 0.9em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
code { background: #f4f4f4; padding: 0 0.2em; }
footer { margin-top: 3em; font-size: 0.8em; color: #666; border-top: 1px solid #ccc; }
"""

# A measured cell, "36.0 [32.0, 40.0] (90)": value, interval, reference value; the HTML sets
# the interval apart (smaller, grey) and the reference on a line of its own.
_MEASURED = re.compile(r"(?P<v>[-–\d.,]+)(?P<ci> \[[-–\d., ]+\])?(?: \((?P<ref>[-\d.,]+)\))?")


def _html_cell(text: str, css_class: str) -> str:
    m = _MEASURED.fullmatch(text)
    if m is None or not (m["ci"] or m["ref"]):
        return f'<td class="{css_class}">{inline_html(text)}</td>'
    body = m["v"]
    if m["ci"]:
        body += f' <span class="ci">{m["ci"].strip()}</span>'
    if m["ref"]:
        body += f'<span class="ref">({m["ref"]})</span>'
    return f'<td class="{css_class}">{body}</td>'


def html_table(t: Table) -> str:
    align = t.align or ["l"] * len(t.header)
    head = "".join(f"<th>{inline_html(h)}</th>" for h in t.header)
    body = []
    for r in t.rows:
        cells = [
            _html_cell(c, _STATUS_CLASS.get(c, align[j] if j < len(align) else "l"))
            for j, c in enumerate(r)
        ]
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def _html_image(b: Image) -> str:
    data = base64.b64encode(Path(b.path).read_bytes()).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(b.caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{inline_html(b.caption)}</figcaption></figure>"
    )


def _html_blocks(blocks: Sequence[Block]) -> list[str]:
    out = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append(f"<h{b.level}>{inline_html(b.text)}</h{b.level}>")
        elif isinstance(b, Paragraph):
            out.append(f"<p>{inline_html(b.text)}</p>")
        elif isinstance(b, Bullets):
            out.append("<ul>" + "".join(f"<li>{inline_html(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            out.append(html_table(b))
        elif isinstance(b, Image):
            out.append(_html_image(b))
        elif isinstance(b, Markdown):
            out += _html_blocks(parse_markdown(b.text))
    return out


def to_html(blocks: Sequence[Block], title: str, footer: str) -> str:
    """A self-contained page: inline CSS, pictures as base64 PNG, no external resources."""
    body = "\n".join(_html_blocks(blocks))
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
        f"{body}\n<footer><p>{inline_html(footer)}</p></footer>\n</body>\n</html>\n"
    )
