"""Generated blocks in committed documents: only the text between a marker pair is replaced,
publishing twice changes nothing, a document without the block is left alone, and a
malformed marker pair is refused with the file, the line and the fix."""

import pytest

from mlnav.report.publish import MarkerError, find_blocks, publish, replace_blocks

DOC = """# Evaluation

Intro, kept.

<!-- generated:begin table1 -->
| stale | table |
<!-- generated:end table1 -->

Between, kept.

  <!-- generated:begin targets -->
  <!-- generated:end targets -->

```markdown
<!-- generated:begin example -->
a marker inside a code block is an example, not a block
```
Prose may name `<!-- generated:begin NAME -->` in inline code.
Outro, kept.
"""


def test_only_the_content_between_the_markers_is_replaced():
    new, done = replace_blocks(DOC, {"table1": "| a | b |\n|---|---|\n| 1 | 2 |"})
    assert done == ["table1"]
    assert new == DOC.replace("| stale | table |\n", "\n| a | b |\n|---|---|\n| 1 | 2 |\n\n")
    # an indented marker pair works too; a block the document lacks is ignored
    new, done = replace_blocks(DOC, {"targets": "PASS", "headline": "not here"})
    assert done == ["targets"]
    assert "  <!-- generated:begin targets -->\n\nPASS\n\n  <!-- generated:end targets -->" in new
    assert new.replace("\nPASS\n\n", "") == DOC


def test_publishing_twice_changes_nothing(tmp_path):
    doc = tmp_path / "evaluation.md"
    doc.write_text(DOC)
    assert publish(doc, {"table1": "new", "targets": "PASS"}) == ["table1", "targets"]
    once = doc.read_text()
    mtime = doc.stat().st_mtime_ns
    assert publish(doc, {"table1": "new", "targets": "PASS"}) == ["table1", "targets"]
    assert doc.read_text() == once and doc.stat().st_mtime_ns == mtime  # not even rewritten
    assert "Intro, kept." in once and "Between, kept." in once and "Outro, kept." in once


def test_documents_without_the_block_are_left_alone(tmp_path):
    doc = tmp_path / "limitations.md"
    doc.write_text("# Limitations\n\nNo generated block.\n")
    assert publish(doc, {"table1": "x"}) == []
    assert doc.read_text() == "# Limitations\n\nNo generated block.\n"
    assert publish(tmp_path / "missing.md", {"table1": "x"}) == []
    assert not (tmp_path / "missing.md").exists()


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("a\n<!-- generated:begin x -->\nb\n", "doc.md:2: block 'x' is never closed"),
        ("<!-- generated:end x -->\n", "doc.md:1: 'generated:end x' without its begin"),
        (
            "<!-- generated:begin x -->\n<!-- generated:end y -->\n",
            "doc.md:2: block 'x' ends as 'y'",
        ),
        (
            "<!-- generated:begin x -->\n<!-- generated:begin y -->\n",
            "doc.md:2: block 'y' begins inside block 'x'",
        ),
        (
            "<!-- generated:begin x -->\n<!-- generated:end x -->\n"
            "<!-- generated:begin x -->\n<!-- generated:end x -->\n",
            "doc.md:3: a second block 'x'",
        ),
        ("<!-- generated:begin x-->\n", "doc.md:1: malformed marker '<!-- generated:begin x-->'"),
        ("text <!-- generated:begin x -->\n", "doc.md:1: malformed marker"),
    ],
)
def test_a_malformed_marker_pair_is_refused_with_the_fix(tmp_path, text, problem):
    doc = tmp_path / "doc.md"
    doc.write_text(text)
    with pytest.raises(MarkerError) as e:
        publish(doc, {"x": "new"})
    assert str(e.value).startswith(f"{doc.parent}/{problem}")
    assert "'<!-- generated:begin NAME -->' and '<!-- generated:end NAME -->'" in str(e.value)
    assert doc.read_text() == text  # nothing written


def test_blocks_are_found_by_name_and_line():
    spans = find_blocks(DOC)
    assert {n: (s.begin, s.end) for n, s in spans.items()} == {
        "table1": (4, 6),
        "targets": (10, 11),
    }


def test_windows_line_ends_are_kept():
    text = "<!-- generated:begin x -->\r\nold\r\n<!-- generated:end x -->\r\n"
    new, _ = replace_blocks(text, {"x": "new"})
    assert new == "<!-- generated:begin x -->\r\n\r\nnew\r\n\r\n<!-- generated:end x -->\r\n"
