"""Generated blocks in committed documents: the report stage (and ``make bench``) rewrite the
text between a pair of markers, each on its own line,

    <!-- generated:begin NAME -->
    ...
    <!-- generated:end NAME -->

so that a rerun updates the figures a document shows and no figure is typed by hand.

Only the content between the markers is replaced; the markers and everything outside them
stay as they are. Publishing the same content again changes nothing. A document without a
given block is left alone; a malformed marker (a typo, an end without its begin, a block
never closed, nested or repeated blocks) is an error naming the file, the line and the fix.
Markers inside code (a fenced block, or `inline`) are text, not markers.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from mlnav.io import write_atomic

BEGIN = "<!-- generated:begin {} -->"
END = "<!-- generated:end {} -->"
_MARKER = re.compile(r"<!-- generated:(begin|end) ([A-Za-z0-9_-]+) -->")
_NAME = re.compile(r"[A-Za-z0-9_-]+")


class MarkerError(ValueError):
    """A malformed pair of generated-block markers."""


@dataclass(frozen=True)
class Span:
    """A block's marker lines: ``begin`` and ``end`` are 0-based line indices."""

    name: str
    begin: int
    end: int


def _problem(source: str, line: int, what: str) -> MarkerError:
    return MarkerError(
        f"{source}:{line + 1}: {what}; a generated block is the two lines "
        f"'{BEGIN.format('NAME')}' and '{END.format('NAME')}' (each on its own line, the same "
        "NAME) with the generated text between them"
    )


def find_blocks(text: str, source: str = "<text>") -> dict[str, Span]:
    """Every generated block of ``text`` by name; :class:`MarkerError` for a malformed one."""
    spans: dict[str, Span] = {}
    open_name, open_line = None, -1
    fence = None  # the fence of the code block the line is in: markers there are examples
    for i, line in enumerate(text.splitlines()):
        s = line.strip()
        if fence is None and s[:3] in ("```", "~~~"):
            fence = s[:3]
            continue
        if fence is not None:
            fence = None if s.startswith(fence) else fence
            continue
        if "<!-- generated:" not in re.sub(r"`[^`]*`", "", s):  # in inline code: prose
            continue
        m = _MARKER.fullmatch(s)
        if m is None:
            raise _problem(source, i, f"malformed marker {s!r}")
        kind, name = m.groups()
        if kind == "begin":
            if open_name is not None:
                raise _problem(source, i, f"block {name!r} begins inside block {open_name!r}")
            if name in spans:
                raise _problem(source, i, f"a second block {name!r}")
            open_name, open_line = name, i
        elif open_name is None:
            raise _problem(source, i, f"'generated:end {name}' without its begin")
        elif name != open_name:
            raise _problem(source, i, f"block {open_name!r} ends as {name!r}")
        else:
            spans[name] = Span(name, open_line, i)
            open_name = None
    if open_name is not None:
        raise _problem(source, open_line, f"block {open_name!r} is never closed")
    return spans


def replace_blocks(
    text: str, blocks: Mapping[str, str], source: str = "<text>"
) -> tuple[str, list[str]]:
    """(``text`` with the content of each of its blocks named in ``blocks`` replaced, the
    names replaced). The content is set between blank lines so Markdown reads it as its own
    paragraphs and tables."""
    for name in blocks:
        if not _NAME.fullmatch(name):
            raise ValueError(f"block name {name!r}: letters, digits, '_' and '-' only")
    spans = find_blocks(text, source)
    lines = text.splitlines(keepends=True)
    newline = "\r\n" if lines and lines[0].endswith("\r\n") else "\n"
    done = []
    # from the last block up, so earlier line indices stay valid
    for span in sorted(spans.values(), key=lambda s: s.begin, reverse=True):
        if span.name not in blocks:
            continue
        body = blocks[span.name].strip("\n").splitlines()
        inner = [newline, *(f"{b}{newline}" for b in body), newline]
        lines[span.begin + 1 : span.end] = inner
        done.append(span.name)
    return "".join(lines), sorted(done)


def publish(path: str | Path, blocks: Mapping[str, str]) -> list[str]:
    """Rewrite the blocks of the document ``path`` that ``blocks`` names; returns the names
    replaced ([] for a missing document or one without such blocks). The file is rewritten
    only when its text changes."""
    path = Path(path)
    if not path.is_file():
        return []
    text = path.read_text(encoding="utf-8")
    new, done = replace_blocks(text, blocks, str(path))
    if new != text:
        write_atomic(path, new)
    return done
