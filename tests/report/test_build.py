"""The evaluation report: headline and targets first, Table I one table per terrain class with
CIs and the paper's values, Table II under one heading, pictures, provenance last; the
generated blocks it publishes; the CLI's error for a missing run."""

import math
import os
import re
import subprocess
import sys
from pathlib import Path

from mlnav.report.build import build_report, command_of, scale_of
from mlnav.report.document import Table, parse_markdown
from mlnav.report.evaluations import evaluation_wall_s, load_runs, variant_order
from mlnav.report.table1 import PAPER_TABLE_I
from mlnav.report.targets import targets
from tests.report.fakes import MODELS_MD, REPORT_SECTIONS, fake_eval_dir, trial, write_run

ROOT = Path(__file__).resolve().parents[2]


def class_tables(md: str) -> dict[str, Table]:
    """Table I of results.md by terrain class: the table after each "### Terrain: <class>"."""
    out, cls = {}, None
    for b in parse_markdown(md):
        if getattr(b, "level", None) == 3 and b.text.startswith("Terrain: "):
            cls = b.text.removeprefix("Terrain: ")
        elif isinstance(b, Table) and cls is not None:
            out[cls], cls = b, None
    return out


def cell(t: Table, variant: str, column: str) -> str:
    row = next(r for r in t.rows if r[0] == variant)
    return row[t.header.index(column)]


def test_report_tables_targets_and_figures(tmp_path):
    ev = fake_eval_dir(tmp_path)
    (tmp_path / "models.md").write_text(MODELS_MD)
    out = tmp_path / "reports"
    r = build_report(ev, tmp_path / "models.md", out, drive_examples=False)
    md = (out / "results.md").read_text()

    # Table I: one table per class, a row per variant in the paper's order
    tables = class_tables(md)
    assert list(tables) == ["benign", "complex"]
    benign, complex_ = tables["benign"], tables["complex"]
    assert [row[0] for row in benign.rows] == [
        "Baseline (baseline)",
        "MLNav† (mlnav_dagger)",
        "Oracle† (oracle_dagger)",
    ]
    assert benign.header[0] == "Variant" and len(benign.header) == 1 + 8  # Table I's metrics
    # Wilson interval of 2/2 successes: centre (1 + 1.92/2) / 2.92 = 0.671, half 1.96·0.49/2.92
    # = 0.329 -> [34.2, 100] %; the paper's Baseline benign is 100, MLNav† benign 99.9
    assert cell(benign, "Baseline (baseline)", "Success rate (%)") == "100 [34.2, 100] (100)"
    assert cell(benign, "MLNav† (mlnav_dagger)", "Success rate (%)").startswith("50.0 [")
    # ACE checks: baseline complex 400 in every bootstrap draw; MLNav† draws of (32, 40) span
    # [32, 40]; the paper's 377 and 90 beside them; Oracle† has no paper value
    checks = [cell(complex_, v, "ACE checks per cycle") for v, *_ in complex_.rows]
    assert checks == ["400 [400, 400] (377)", "36.0 [32.0, 40.0] (90)", "20.0 [20.0, 20.0]"]
    assert [cell(complex_, v, "Safety violations") for v, *_ in complex_.rows] == ["0", "0", "1"]
    assert cell(complex_, "Baseline (baseline)", "Overthink rate (%)") == "100 [100, 100] (20)"
    assert PAPER_TABLE_I["ace_checks_per_cycle"]["complex"]["baseline"] == 377

    # Targets, by hand from the docstring of fake_eval_dir:
    #   complex 36 / 400 = 0.090 <= 0.1 PASS; benign 30 / 250 = 0.120 shown only (info)
    #   success benign 50 < 100 MISS; complex 100 >= 50 PASS
    #   vs Baseline†: no baseline_dagger run, n/a
    #   vs Oracle† benign 30 / 20 = 1.50 > 1.1 MISS; complex 36 / 20 = 1.80 > 1.25 MISS
    #   safety violations 0 + 0 + 1 = 1 MISS
    assert (
        "| ACE checks MLNav† / Baseline | complex | 0.090 [0.080, 0.100] = 36.0 / 400 | ≤ 0.1 | PASS |"
        in md
    )
    assert (
        "| ACE checks MLNav† / Baseline | benign | 0.120 [0.100, 0.150] = 30.0 / 250 | ≤ 0.1 on complex only | info |"
        in md
    )
    assert (
        "| Success rate MLNav† vs Baseline (%) | benign | 50.0 vs 100 | ≥ Baseline | MISS |" in md
    )
    assert (
        "| Success rate MLNav† vs Baseline (%) | complex | 100 vs 50.0 | ≥ Baseline | PASS |" in md
    )
    assert (
        "| ACE checks MLNav† / Oracle† | benign | 1.50 [1.50, 1.50] = 30.0 / 20.0 | ≤ 1.1 | MISS |"
        in md
    )
    assert (
        "| ACE checks MLNav† / Oracle† | complex | 1.80 [1.60, 2.00] = 36.0 / 20.0 | ≤ 1.25 | MISS |"
        in md
    )
    assert (
        "| ACE checks MLNav† / Baseline† | complex | no baseline_dagger run | ≤ 0.25 | n/a |" in md
    )
    # Under each ratio to a baseline, Oracle†'s (shown): complex 20 / 400 = 0.050.
    assert (
        "| ACE checks Oracle† / Baseline | complex | 0.050 [0.050, 0.050] = 20.0 / 400 "
        "| shown: the perfect heuristic's | info |" in md
    )
    assert "| Safety violations, all 3 variants | all | 1 | = 0 | MISS |" in md
    statuses = [t.status for t in r.targets]
    per_class = {
        "benign": ["info", "info", "n/a", "n/a", "MISS", "MISS"],
        "complex": ["PASS", "info", "n/a", "n/a", "PASS", "MISS"],
    }
    assert statuses == [*per_class["benign"], *per_class["complex"], "MISS"]

    # Table II under one heading (models.md's own title dropped), figures beside the markdown
    headings = re.findall(r"^#+ (.*)$", md, flags=re.M)
    assert [h for h in headings if h.startswith("Table II:") or "Heuristic models" in h] == [
        "Table II: heuristic models"
    ]
    body = MODELS_MD.split("\n", 2)[2].strip()
    assert body in md
    assert "## Example drives" not in md
    for metric in (
        "success_rate_pct",
        "path_inefficiency_pct",
        "ace_checks_per_cycle",
        "overthink_rate_pct",
    ):
        assert (out / "figures" / f"{metric}.png").stat().st_size > 1000
        assert f"](figures/{metric}.png)" in md
    assert "abc123" in md

    page = (out / "index.html").read_text()
    assert page.count("data:image/png;base64,") == 4
    assert not re.search(r"https?://", page)
    assert '<td class="r">1,234</td>' in page and "<strong>4</strong>" in page
    assert '<td class="pass">PASS</td>' in page and '<td class="miss">MISS</td>' in page
    assert page.rstrip().endswith("</html>")
    assert "<footer><p>Generated " in page and "<code>abc123</code>" in page
    assert not list(out.rglob("*.tmp*"))  # every output renamed into place


def test_the_page_leads_with_the_headline_and_ends_with_the_provenance(tmp_path):
    ev = fake_eval_dir(tmp_path)
    (tmp_path / "models.md").write_text(MODELS_MD)
    build_report(ev, tmp_path / "models.md", tmp_path / "out", drive_examples=False)
    md = (tmp_path / "out" / "results.md").read_text()
    sections = re.findall(r"^## (.+)$", md, flags=re.M)
    assert sections == REPORT_SECTIONS
    # the fingerprints are in the provenance, after everything else
    assert md.index("`fp-baseline`") > md.index("## Provenance")


def test_missing_variants_and_models_are_said_not_failed(tmp_path):
    ev = tmp_path / "eval"
    write_run(ev, "sobel_dagger", [trial("sobel_dagger", "benign", 0, 50)])
    write_run(ev, "mlnav_dagger_beta20", [trial("mlnav_dagger_beta20", "benign", 0, 40)])
    write_run(ev, "baseline_dagger", [trial("baseline_dagger", "benign", 0, 60)])
    runs = load_runs(ev)
    # paper columns first in the paper's order, then the others alphabetically
    assert [r.name for r in runs] == ["baseline_dagger", "sobel_dagger", "mlnav_dagger_beta20"]
    assert variant_order(["zeta", "mlnav", "alpha", "baseline"]) == [
        "baseline",
        "mlnav",
        "alpha",
        "zeta",
    ]
    t = targets(runs, ["benign"])
    assert [x.status for x in t] == ["n/a"] * 6 + ["PASS"]
    assert t[0].measured == "no mlnav_dagger or baseline run"
    r = build_report(ev, tmp_path / "missing.md", tmp_path / "out", drive_examples=False)
    md = (tmp_path / "out" / "results.md").read_text()
    assert "not found" in md and "python -m pipelines.compare" in md
    assert "python -m pipelines.compare" in r.blocks["table2"]


def test_generated_blocks_name_the_scale_and_are_published(tmp_path):
    """The blocks the documents show: written to reports/blocks/, published into the
    documents that mark them, each naming the scale and the command."""
    ev = fake_eval_dir(tmp_path)
    (tmp_path / "models.md").write_text(MODELS_MD)
    readme = tmp_path / "README.md"
    readme.write_text(
        "# MLNav\n\n<!-- generated:begin headline -->\nstale headline\n<!-- generated:end headline -->\n"
    )
    evaluation = tmp_path / "evaluation.md"
    evaluation.write_text(
        "## Table I\n<!-- generated:begin table1 -->\n<!-- generated:end table1 -->\n"
        "## Targets\n<!-- generated:begin targets -->\n<!-- generated:end targets -->\n"
    )
    untouched = tmp_path / "limitations.md"
    untouched.write_text("no blocks here\n")
    out = tmp_path / "reports"
    docs = [readme, evaluation, untouched, tmp_path / "absent.md"]
    r = build_report(
        ev,
        tmp_path / "models.md",
        out,
        drive_examples=False,
        eval_overrides=["scale=paper"],
        publish_to=docs,
    )
    assert r.published == {
        str(readme): ["headline"],
        str(evaluation): ["table1", "targets"],
        str(untouched): [],
        str(tmp_path / "absent.md"): [],
    }
    assert untouched.read_text() == "no blocks here\n"
    for name in ("headline", "table1", "targets", "table2"):
        text = (out / "blocks" / f"{name}.md").read_text()
        assert (
            "Scale **paper**" in text and "`python -m pipelines.set_params scale=paper`" in text
        ), name
    head = readme.read_text()
    assert head.startswith("# MLNav\n\n<!-- generated:begin headline -->\n\n*Generated by")
    assert "stale headline" not in head and r.blocks["headline"] in head
    # the compact Table I and the ratios against the targets, with their verdicts
    assert "| MLNav† (mlnav_dagger) | 50.0 (99.9) | 100 (69.3) | 30.0 (39) | 36.0 (90) |" in head
    assert (
        "| ACE checks MLNav† / Baseline | ≤ 0.1 (complex) | 0.120 [0.100, 0.150] = 30.0 / 250 **info** |"
        in head
    )
    # a goal that differs between the classes names each
    assert "| ACE checks MLNav† / Oracle† | ≤ 1.1 benign, ≤ 1.25 complex | 1.50 [" in head
    assert "Safety violations, all 3 variants: 1 (goal = 0) **MISS**" in head
    assert "| unet | 1,234 | 80.1 / 85 |" in head  # compact Table II
    table1 = evaluation.read_text()
    assert "**Terrain: complex**" in table1 and "36.0 [32.0, 40.0] (90)" in table1
    assert "| Safety violations, all 3 variants | all | 1 | = 0 | MISS |" in table1
    # a rerun of the same inputs changes nothing
    before = {d: d.read_text() for d in (readme, evaluation)}
    build_report(
        ev,
        tmp_path / "models.md",
        out,
        drive_examples=False,
        eval_overrides=["scale=paper"],
        publish_to=docs,
    )
    assert {d: d.read_text() for d in (readme, evaluation)} == before


def test_the_scale_is_read_from_the_evaluations_overrides():
    assert scale_of(["scale=demo", "runner=local"]) == "demo"
    assert scale_of(["runner=local"]) is None


def run_cli(tmp_path, *args):
    env = {k: v for k, v in os.environ.items() if k != "MLNAV_DEBUG"}  # no traceback wanted
    return subprocess.run(
        [sys.executable, "-m", "pipelines.report", *args, f"hydra.run.dir={tmp_path / 'hydra'}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def test_cli_missing_eval_dir_names_the_fix(tmp_path):
    p = run_cli(tmp_path, "eval_dir=/nope")
    assert p.returncode == 2
    assert "run python -m pipelines.evaluate first" in p.stderr
    assert "Traceback" not in p.stderr


def test_cli_writes_the_report(tmp_path):
    ev = fake_eval_dir(tmp_path)
    out = tmp_path / "reports"
    p = run_cli(tmp_path, f"eval_dir={ev}", f"out_dir={out}", "drive_examples=false")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().endswith(f"report: {out / 'index.html'}")
    assert (out / "results.md").is_file()
    assert "published" not in p.stdout  # publish=false by default: no document is touched


def test_cli_refuses_a_malformed_marker_in_a_document(tmp_path):
    ev = fake_eval_dir(tmp_path)
    doc = tmp_path / "README.md"
    doc.write_text("<!-- generated:begin headline -->\nstale\n")
    p = run_cli(
        tmp_path,
        f"eval_dir={ev}",
        f"out_dir={tmp_path / 'reports'}",
        "drive_examples=false",
        "publish=true",
        f"documents=[{doc}]",
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert f"{doc}:1: block 'headline' is never closed" in p.stderr
    assert doc.read_text() == "<!-- generated:begin headline -->\nstale\n"


def test_fail_first_targets_follow_when_it_was_evaluated(tmp_path):
    """MLNav†-FF rows are measured against Baseline and Oracle†-FF (the same pose order)."""
    ev = fake_eval_dir(tmp_path)
    write_run(
        ev,
        "mlnav_dagger_ff",
        [trial("mlnav_dagger_ff", "complex", 0, 30), trial("mlnav_dagger_ff", "benign", 0, 25)],
    )
    write_run(
        ev,
        "oracle_dagger_ff",
        [trial("oracle_dagger_ff", "complex", 0, 15), trial("oracle_dagger_ff", "benign", 0, 15)],
    )
    (tmp_path / "models.md").write_text(MODELS_MD)
    r = build_report(ev, tmp_path / "models.md", tmp_path / "reports", drive_examples=False)
    md = (tmp_path / "reports" / "results.md").read_text()
    rows = [row[0] for row in class_tables(md)["complex"].rows]
    assert rows[-2:] == ["MLNav†-FF (mlnav_dagger_ff)", "Oracle†-FF (oracle_dagger_ff)"]
    assert (
        # one terrain: no interval to claim
        "| ACE checks MLNav†-FF / Baseline | complex | 0.075 = 30.0 / 400 | ≤ 0.1 | PASS |" in md
    )
    assert (
        "| ACE checks MLNav†-FF / Oracle†-FF | complex | 2.00 = 30.0 / 15.0 | ≤ 1.25 | MISS |" in md
    )
    # two pairs × (4 targets and 2 bounds × 2 classes) + safety
    assert len(r.targets) == 2 * 12 + 1


def test_the_provenance_names_each_scales_own_command():
    assert command_of("demo").startswith("`make demo`")
    assert command_of("full").startswith("`make full`")
    # the long scales resume with set_params + dvc repro (dvc exp run deletes unfinished work)
    assert command_of("paper").startswith("`python -m pipelines.set_params scale=paper`")
    assert "scale unknown" in command_of(None)


def test_a_resumed_evaluation_counts_every_sitting():
    fresh = {"trials": 6, "run": {"wall_s": 90.0, "trials_run": 6, "trial_wall_s_sum": 170.0}}
    # the last call found every trial done: its 1 s wall says nothing of the work
    resumed = {
        "trials": 6,
        "run": {
            "wall_s": 1.0,
            "trials_run": 0,
            "trial_wall_s_sum": 240.0,
            "runner": {"workers": 2},
        },
    }
    assert evaluation_wall_s(fresh) == 90.0
    assert evaluation_wall_s(resumed) == 120.0
    assert math.isnan(evaluation_wall_s({"trials": 6}))
    # on Ray the trials run at once are its actors; left to the cluster, the time is unknown
    on_ray = {**resumed["run"], "runner": {"kind": "ray", "num_actors": 4}}
    assert evaluation_wall_s({"trials": 6, "run": on_ray}) == 60.0
    cluster = {**resumed["run"], "runner": {"kind": "ray", "num_actors": None}}
    assert math.isnan(evaluation_wall_s({"trials": 6, "run": cluster}))
    # what the runner recorded beats the config: per trial, else the last call's
    assert evaluation_wall_s({"trials": 6, "run": {**cluster, "parallelism": 3}}) == 80.0
    recorded = {**cluster, "parallelism": 3, "sittings_wall_s": 100.0}
    assert evaluation_wall_s({"trials": 6, "run": recorded}) == 100.0


def test_the_provenance_counts_terrains_without_a_start(tmp_path):
    from mlnav.report.build import gather_inputs, provenance_line
    from mlnav.sim.metrics import NO_START
    from tests.report.fakes import trial, write_run

    ev = tmp_path / "eval"
    for v in ("baseline", "mlnav_dagger"):
        rows = [trial(v, "complex", i, 100) for i in range(3)]
        rows[2].update(outcome=NO_START, success=False, cycles=0)
        write_run(ev, v, rows)
    line = provenance_line(gather_inputs(ev, tmp_path / "models.md", [], None))
    assert (
        "2 variants, 3 trials each on complex terrain (1 without a start, left out of every "
        "figure), evaluated by" in line
    )
