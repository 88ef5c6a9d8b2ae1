"""Table III: the real-terrain suite's runs per window and pooled, with CIs as Table I writes
them, the paper's Table III beside them, the pooled ratio and its targets; published as the
table3 block; and said to be not run (with the reason) when the runs are absent or every
window was skipped."""

import re

from mlnav.report.build import build_report
from mlnav.report.document import Table, parse_markdown
from mlnav.report.table3 import load_real, paper_checks_ratios, paper_table, window_tables
from tests.report.fakes import (
    MODELS_MD,
    fake_eval_dir,
    fake_real_eval_dir,
    skip_record,
    trial,
    write_run,
)


def section_tables(md: str, section: str) -> dict[str, Table]:
    """The tables of one "## <section>" of results.md, by their "### <title>"."""
    out, title, inside = {}, None, False
    for b in parse_markdown(md):
        level = getattr(b, "level", None)
        if level == 2:
            inside = b.text == section
        elif inside and level == 3:
            title = b.text
        elif inside and isinstance(b, Table) and title is not None:
            out[title], title = b, None
    return out


def cell(t: Table, variant: str, column: str) -> str:
    row = next(r for r in t.rows if r[0] == variant)
    return row[t.header.index(column)]


def report(tmp_path, real_eval_dir, **kw):
    ev = fake_eval_dir(tmp_path)
    (tmp_path / "models.md").write_text(MODELS_MD)
    out = tmp_path / "reports"
    r = build_report(
        ev, tmp_path / "models.md", out, drive_examples=False, real_eval_dir=real_eval_dir, **kw
    )
    return r, (out / "results.md").read_text()


def test_table3_per_window_and_pooled_with_the_papers_beside(tmp_path):
    r, md = report(tmp_path, fake_real_eval_dir(tmp_path))
    tables = section_tables(md, "Table III: real terrain")
    assert list(tables) == [
        "Terrain: dem:gale_a",
        "Terrain: dem:gale_b",
        "Terrain: all windows pooled (real)",
        "Paper Table III (Perseverance, Sols 122 and 178)",
    ]
    pooled = tables["Terrain: all windows pooled (real)"]
    assert [row[0] for row in pooled.rows] == [
        "Baseline (baseline)",
        "Baseline† (baseline_dagger)",
        "MLNav† (mlnav_dagger)",
        "Oracle† (oracle_dagger)",
    ]
    assert pooled.header == [
        "Variant",
        "Success rate (%)",
        "ACE checks per cycle",
        "Path inefficiency (%)",
        "Overthink rate (%)",
        "Safety violations",
    ]
    # MLNav† pooled: (40 + 20 + 30 + 28) / 4 = 29.5, bootstrap draws of those four span
    # [20, 40]; gale_a alone (40 + 20) / 2 = 30; no paper value on our windows
    assert cell(pooled, "MLNav† (mlnav_dagger)", "ACE checks per cycle").startswith("29.5 [")
    assert cell(tables["Terrain: dem:gale_a"], "MLNav† (mlnav_dagger)", "ACE checks per cycle") == (
        "30.0 [20.0, 40.0]"
    )
    # Wilson interval of 4/4: centre (1 + 3.84/8) / 1.96 = 0.755, half 0.245 -> [51.0, 100]
    assert cell(pooled, "Baseline (baseline)", "Success rate (%)") == "100 [51.0, 100]"
    assert cell(pooled, "Oracle† (oracle_dagger)", "Safety violations") == "0"
    # Baseline overthinks (> 275 checks) in 3 of its 4 trials: 75 %
    assert cell(pooled, "Baseline (baseline)", "Overthink rate (%)").startswith("75.0 [")
    paper = tables["Paper Table III (Perseverance, Sols 122 and 178)"]
    assert paper.rows[0] == ["Sol 122", "Baseline", "3.1", "284", "8.3"]
    assert paper.rows[3] == ["Sol 178", "MLNav", "0.66", "28.3", "0"]
    # the pooled ratio 29.5 / 295 = 0.100, the paper's 42.7 / 284 = 0.150, 28.3 / 271 = 0.104
    assert (
        "ACE checks per cycle, MLNav† / Baseline, the windows pooled: 0.100 [0.086, 0.113] = 29.5 / 295 "
        "(paper, MLNav / Baseline: Sol 122 0.150, Sol 178 0.104)." in md
    )
    # targets: 0.100 <= 0.2 PASS; success 100 >= 100 PASS; no violation in 4 variants PASS
    assert (
        "| ACE checks MLNav† / Baseline | real | 0.100 [0.086, 0.113] = 29.5 / 295 | ≤ 0.2 (1/5) | PASS |"
        in md
    )
    assert "| Success rate MLNav† vs Baseline (%) | real | 100 vs 100 | ≥ Baseline | PASS |" in md
    assert "| Safety violations, all 4 variants | real | 0 | = 0 | PASS |" in md
    assert [(t.terrain_class, t.status) for t in r.targets][-3:] == [("real", "PASS")] * 3
    # Table III comes after Table II and before the figures
    assert md.index("## Table II") < md.index("## Table III") < md.index("## Figures")
    # the README's headline gets the pooled line
    assert (
        "Real terrain (Table III, 2 Gale DEM windows pooled, 4 trials each): Baseline 100 % "
        "success, 295 ACE checks/cycle; MLNav† 100 % success, 29.5 ACE checks/cycle."
        in r.blocks["headline"]
    )


def test_table3_targets_miss_when_mlnav_checks_exceed_a_fifth(tmp_path):
    ev = tmp_path / "eval_real"
    write_run(ev, "baseline", [trial("baseline", "dem:w", 0, 100)], skipped=[])
    write_run(
        ev,
        "mlnav_dagger",
        [trial("mlnav_dagger", "dem:w", 0, 25, success=False, violations=1)],
        skipped=[],
    )
    real = load_real(ev)
    assert real.classes == ["dem:w", "real"] and real.windows == ["dem:w"]
    r, md = report(tmp_path, ev)
    # 25 / 100 = 0.250 > 0.2 MISS; success 0 < 100 MISS; one violation MISS
    assert (
        # one pair per window: no interval to claim
        "| ACE checks MLNav† / Baseline | real | 0.250 = 25.0 / 100 | ≤ 0.2 (1/5) | MISS |" in md
    )
    assert [t.status for t in r.targets][-3:] == ["MISS", "MISS", "MISS"]


def test_the_table3_block_is_published_into_its_document(tmp_path):
    doc = tmp_path / "evaluation.md"
    doc.write_text("## Table III\n<!-- generated:begin table3 -->\n<!-- generated:end table3 -->\n")
    r, _ = report(tmp_path, fake_real_eval_dir(tmp_path), publish_to=[doc])
    assert r.published == {str(doc): ["table3"]}
    text = doc.read_text()
    assert r.blocks["table3"] in text
    assert "**Terrain: all windows pooled (real)**" in text or "### Terrain: all" in text
    assert "| ACE checks MLNav† / Baseline | real | 0.100 [0.086, 0.113] = 29.5 / 295 |" in text
    assert (tmp_path / "reports" / "blocks" / "table3.md").read_text().strip() == r.blocks[
        "table3"
    ].strip()


def test_the_report_says_table3_was_not_run_without_its_runs(tmp_path):
    r, md = report(tmp_path, tmp_path / "absent")
    line = (
        f"Table III (real terrain) was not run: `{tmp_path / 'absent'}` holds no "
        "`<variant>/aggregate.json` (`dvc repro evaluate_real_classic evaluate_real_learned`)."
    )
    assert line in md and line in r.blocks["table3"] and line in r.blocks["headline"]
    assert not section_tables(md, "Table III: real terrain")
    assert all(t.terrain_class != "real" for t in r.targets)  # no Table III targets


def test_the_report_says_table3_was_not_run_when_every_window_was_skipped(tmp_path):
    ev = tmp_path / "eval_real"
    records = [skip_record("gale_a", "../shared/m.tif"), skip_record("gale_b", "../shared/m.tif")]
    for v in ("baseline", "mlnav_dagger"):
        write_run(ev, v, [], skipped=records)
    real = load_real(ev)
    assert real.classes == [] and len(real.skipped) == 2
    _, md = report(tmp_path, ev)
    assert (
        "Table III (real terrain) was not run: skipped: ../shared/m.tif not found (every window "
        "of the suite)." in md
    )


def test_a_folder_of_synthetic_runs_is_not_table3(tmp_path):
    ev = fake_eval_dir(tmp_path)  # benign and complex only
    assert load_real(ev).not_run == (
        f"`{ev}` holds no real-terrain results (classes dem:<window> and real)"
    )


def test_windows_skipped_beside_others_are_named(tmp_path):
    _, md = report(tmp_path, fake_real_eval_dir(tmp_path, skipped=["gale_c"]))
    assert "Windows not run: dem:gale_c: skipped: ../shared/dem.tif not found." in md
    assert len(window_tables(load_real(tmp_path / "eval_real"))) == 3  # gale_a, gale_b, real


def test_the_papers_table3_as_printed():
    # MLNav / Baseline ACE checks: Sol 122 42.7 / 284 = 0.150, Sol 178 28.3 / 271 = 0.104
    assert {k: round(v, 3) for k, v in paper_checks_ratios().items()} == {
        "Sol 122": 0.150,
        "Sol 178": 0.104,
    }
    t = paper_table()
    assert [r[:2] for r in t.rows] == [
        ["Sol 122", "Baseline"],
        ["Sol 122", "MLNav"],
        ["Sol 178", "Baseline"],
        ["Sol 178", "MLNav"],
    ]
    assert re.fullmatch(r"[\d.]+", t.rows[1][3])
