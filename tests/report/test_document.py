"""The report's documents: Markdown tables parse back into blocks, and the HTML page a
newcomer opens at 1400 px reads top down (headline and targets first, provenance last) with
no table too wide for the window."""

import json
import re
import shutil
import subprocess
from html.parser import HTMLParser

import pytest

from mlnav.report.build import build_report
from mlnav.report.document import MAX_TABLE_COLUMNS, parse_markdown
from tests.report.fakes import (
    MODELS_MD,
    REPORT_SECTIONS,
    every_variant_eval_dir,
    models_md_of_five_models,
)

WINDOW_PX = 1400


def test_markdown_tables_convert_to_html_blocks():
    blocks = parse_markdown(MODELS_MD)
    assert [type(b).__name__ for b in blocks] == ["Heading", "Table", "Paragraph"]
    table = blocks[1]
    assert table.header == ["Model", "Params", "Val acc (%) ours / paper"]
    assert table.rows == [["unet", "1,234", "80.1 / 85"]] and table.align == ["l", "r", "r"]


class PageOutline(HTMLParser):
    """The h2 headings in order and the column count of every table row."""

    def __init__(self):
        super().__init__()
        self.h2, self.row_widths, self._in_h2, self._cells = [], [], False, None

    def handle_starttag(self, tag, attrs):
        if tag == "h2":
            self._in_h2 = True
            self.h2.append("")
        elif tag == "tr":
            self._cells = 0
        elif tag in ("td", "th") and self._cells is not None:
            self._cells += 1

    def handle_endtag(self, tag):
        if tag == "h2":
            self._in_h2 = False
        elif tag == "tr":
            self.row_widths.append(self._cells)
            self._cells = None

    def handle_data(self, data):
        if self._in_h2:
            self.h2[-1] += data


@pytest.fixture(scope="module")
def full_page(tmp_path_factory):
    """index.html of every variant on two classes and a five-model Table II."""
    tmp = tmp_path_factory.mktemp("page")
    (tmp / "models.md").write_text(models_md_of_five_models())
    build_report(every_variant_eval_dir(tmp), tmp / "models.md", tmp / "out", drive_examples=False)
    return tmp / "out" / "index.html"


def test_the_page_leads_with_the_results_and_no_table_is_too_wide(full_page):
    outline = PageOutline()
    outline.feed(full_page.read_text())
    assert outline.h2 == REPORT_SECTIONS
    # 11 variants × 8 metrics: as rows and columns of one table per class, never 2 + 11 wide
    assert outline.row_widths and max(outline.row_widths) <= MAX_TABLE_COLUMNS
    page = full_page.read_text()
    assert len(re.findall(r"<h\d>[^<]*(Table II:|Heuristic models)", page)) == 1


def browser() -> str | None:
    return next(
        (b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None
    )


# Written into a copy of the page: the page's width and each table's right edge, in px.
PROBE = """<script>window.addEventListener("load", () => {
  const right = [...document.querySelectorAll("table, figure")].map(
    (t) => Math.ceil(t.getBoundingClientRect().right));
  document.body.setAttribute("data-probe", JSON.stringify(
    {page: document.documentElement.scrollWidth, right: right}));
});</script>"""


@pytest.mark.skipif(browser() is None, reason="no headless Chromium (apt-get install chromium)")
def test_the_page_fits_a_1400_px_window_in_a_headless_browser(full_page, tmp_path):
    probe = tmp_path / "probe.html"
    probe.write_text(full_page.read_text().replace("</body>", PROBE + "</body>"))
    out = subprocess.run(
        [
            browser(),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            f"--window-size={WINDOW_PX},2000",
            "--dump-dom",
            probe.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    m = re.search(r'data-probe="([^"]*)"', out)
    assert m, f"the browser printed no probe: {out[:500]}"
    widths = json.loads(m.group(1).replace("&quot;", '"'))
    assert widths["page"] <= WINDOW_PX, widths
    assert widths["right"] and max(widths["right"]) <= WINDOW_PX, widths
