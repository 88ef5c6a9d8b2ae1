"""The evaluation report: Table I with CIs and the paper's values, targets, Table II, pictures,
example drives re-driven from the recorded seeds, and the CLI's error for a missing run."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from mlnav.report.results import (
    PAPER_TABLE_I,
    build_report,
    compose_eval_config,
    load_runs,
    parse_markdown,
    targets,
    variant_order,
)
from mlnav.sim.metrics import aggregate
from mlnav.sim.montecarlo import config_fingerprint, evaluate, json_safe, rows_to_csv
from mlnav.sim.runners import LocalRunner

ROOT = Path(__file__).resolve().parents[2]
MODELS_MD = """# Heuristic models (paper Table II)

| Model | Params | Val acc (%) ours / paper |
|---|---:|---:|
| unet | 1,234 | 80.1 / 85 |

Trained on **4** terrains.
"""


def trial(variant, cls, i, checks, success=True, ineff=5.0, violations=0):
    """One trials.csv row; every trial has 10 cycles, so cycle-pooled means are plain means."""
    outcome = "success" if success else ("safety_violation" if violations else "no_path")
    return {
        "variant": variant,
        "trial_id": f"{cls}-0000-{i:02d}",
        "terrain_name": cls,
        "terrain_class": cls,
        "terrain_index": 0,
        "terrain_seed": 123,
        "pair_index": i,
        "slope_deg": 3.0,
        "k": 0.05,
        "start_x": 1.0,
        "start_y": 2.0,
        "start_psi": 0.0,
        "goal_x": 9.0,
        "goal_y": 2.0,
        "outcome": outcome,
        "success": success,
        "safety_violations": violations,
        "cycles": 10,
        "driven_m": 9.0,
        "straight_m": 8.0,
        "path_inefficiency_pct": ineff if success else float("nan"),
        "ace_checks_per_cycle": float(checks),
        "overthink_rate_pct": 100.0 if checks > 275 else 0.0,
        "paths_evaluated_per_cycle": checks / 10,
        "first_pass_rank_mean": 1.0,
        "heuristic_fallbacks": 0,
        "planning_ms_per_cycle": 12.0,
        "terrain_s": 0.1,
        "wall_s": 1.0,
    }


def write_run(eval_dir, variant, rows):
    out = eval_dir / variant
    out.mkdir(parents=True)
    (out / "trials.csv").write_text(rows_to_csv(rows))
    agg = {
        "variant": variant,
        "experiment": variant,
        "trials": len(rows),
        "by_class": aggregate(rows, ci=True),
        "all": aggregate(rows, key="variant", ci=True)[variant],
        "config": {
            "tree": "default",
            "heuristic": "none",
            "alpha": 1.0,
            "beta": 0.0,
            "min_ace_checks": 0,
            "fingerprint": f"fp-{variant}",
            "code_version": "abc123",
        },
    }
    (out / "aggregate.json").write_text(json.dumps(json_safe(agg), indent=2))


def fake_eval_dir(tmp_path):
    """ACE checks per cycle (benign | complex), success (benign | complex):
    baseline       250 = (200 + 300)/2 | 400         2/2 | 1/2
    mlnav_dagger    30                 |  36 = (32 + 40)/2   1/2 | 2/2
    oracle_dagger   20                 |  20         2/2 | 1/2, one safety violation
    """
    ev = tmp_path / "eval"
    write_run(
        ev,
        "baseline",
        [
            trial("baseline", "benign", 0, 200),
            trial("baseline", "benign", 1, 300),
            trial("baseline", "complex", 0, 400),
            trial("baseline", "complex", 1, 400, success=False),
        ],
    )
    write_run(
        ev,
        "mlnav_dagger",
        [
            trial("mlnav_dagger", "benign", 0, 30),
            trial("mlnav_dagger", "benign", 1, 30, success=False),
            trial("mlnav_dagger", "complex", 0, 32),
            trial("mlnav_dagger", "complex", 1, 40),
        ],
    )
    write_run(
        ev,
        "oracle_dagger",
        [
            trial("oracle_dagger", "benign", 0, 20),
            trial("oracle_dagger", "benign", 1, 20),
            trial("oracle_dagger", "complex", 0, 20),
            trial("oracle_dagger", "complex", 1, 20, success=False, violations=1),
        ],
    )
    (ev / "notes").mkdir()  # a folder without aggregate.json is not a run
    return ev


def test_report_tables_targets_and_figures(tmp_path):
    ev = fake_eval_dir(tmp_path)
    (tmp_path / "models.md").write_text(MODELS_MD)
    out = tmp_path / "reports"
    r = build_report(ev, tmp_path / "models.md", out, drive_examples=False)
    md = (out / "results.md").read_text()

    # Table I: a column per variant, paper order, paper value in parentheses
    assert (
        "| Metric | Terrain | baseline (Baseline) | mlnav_dagger (MLNav†) | oracle_dagger (Oracle†) |"
        in md
    )
    # Wilson interval of 2/2 successes: centre (1 + 1.92/2) / 2.92 = 0.671, half 1.96·0.49/2.92
    # = 0.329 -> [34.2, 100] %; the paper's Baseline benign is 100, MLNav† benign 99.9
    assert "| Success rate (%) | benign | 100 [34.2, 100] (100) | 50.0 [" in md
    # ACE checks: baseline complex 400 in every bootstrap draw; MLNav† draws of (32, 40) span
    # [32, 40]; the paper's 377 and 90 beside them; Oracle† has no paper value
    assert (
        "| ACE checks per cycle | complex | 400 [400, 400] (377) | 36.0 [32.0, 40.0] (90) | 20.0 [20.0, 20.0] |"
        in md
    )
    assert "| Safety violations | complex | 0 | 0 | 1 |" in md
    assert "| Overthink rate (%) | complex | 100 [100, 100] (20) |" in md
    assert PAPER_TABLE_I["ace_checks_per_cycle"]["complex"]["baseline"] == 377

    # Targets, by hand from the docstring of fake_eval_dir:
    #   complex 36 / 400 = 0.090 <= 0.1 PASS; benign 30 / 250 = 0.120 shown only (info)
    #   success benign 50 < 100 MISS; complex 100 >= 50 PASS
    #   vs Oracle† benign 30 / 20 = 1.50 <= 1.5 PASS; complex 36 / 20 = 1.80 MISS
    #   safety violations 0 + 0 + 1 = 1 MISS
    assert "| ACE checks MLNav† / Baseline | complex | 0.090 = 36.0 / 400 | ≤ 0.1 | PASS |" in md
    assert (
        "| ACE checks MLNav† / Baseline | benign | 0.120 = 30.0 / 250 | ≤ 0.1 on complex only | info |"
        in md
    )
    assert (
        "| Success rate MLNav† vs Baseline (%) | benign | 50.0 vs 100 | ≥ Baseline | MISS |" in md
    )
    assert (
        "| Success rate MLNav† vs Baseline (%) | complex | 100 vs 50.0 | ≥ Baseline | PASS |" in md
    )
    assert "| ACE checks MLNav† / Oracle† | benign | 1.50 = 30.0 / 20.0 | ≤ 1.5 | PASS |" in md
    assert "| ACE checks MLNav† / Oracle† | complex | 1.80 = 36.0 / 20.0 | ≤ 1.5 | MISS |" in md
    assert "| Safety violations, all 3 variants | all | 1 | = 0 | MISS |" in md
    assert [t.status for t in r.targets] == ["info", "MISS", "PASS", "PASS", "PASS", "MISS", "MISS"]

    # Table II verbatim, figures beside the markdown, no drives asked for
    assert MODELS_MD.strip() in md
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
    assert [x.status for x in t] == ["n/a", "n/a", "n/a", "PASS"]
    assert t[0].measured == "no mlnav_dagger or baseline run"
    build_report(ev, tmp_path / "missing.md", tmp_path / "out", drive_examples=False)
    md = (tmp_path / "out" / "results.md").read_text()
    assert "not found" in md and "python -m pipelines.compare" in md


def test_markdown_tables_convert_to_html_blocks():
    blocks = parse_markdown(MODELS_MD)
    assert [type(b).__name__ for b in blocks] == ["Heading", "Table", "Paragraph"]
    table = blocks[1]
    assert table.header == ["Model", "Params", "Val acc (%) ours / paper"]
    assert table.rows == [["unet", "1,234", "80.1 / 85"]] and table.align == ["l", "r", "r"]


def test_compose_inside_a_running_hydra_app_keeps_its_state():
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose_eval_config("sobel_dagger", ["scale=test"])
        assert GlobalHydra.instance().is_initialized()
    assert cfg["heuristic"]["kind"] == "sobel" and cfg["eval"]["n_terrains"] == 1


def test_example_drives_are_the_recorded_trials(tmp_path):
    """Real test-scale runs; the report re-drives their trials from the seeds and draws them."""
    from omegaconf import OmegaConf

    ev = tmp_path / "eval"
    for variant in ("baseline_dagger", "sobel_dagger"):
        with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
            cfg = compose(
                "evaluate",
                overrides=[
                    "scale=test",
                    f"experiment={variant}",
                    f"eval.out_dir={ev / variant}",
                    f"eval.dataset_dir={tmp_path / 'no_dataset'}",
                    "eval.progress=false",
                ],
            )
        cfg = OmegaConf.to_container(cfg, resolve=True)
        evaluate(cfg, LocalRunner(1))
        # out_dir, dataset_dir and progress do not enter the fingerprint
        assert config_fingerprint(cfg) == config_fingerprint(
            compose_eval_config(variant, ["scale=test"])
        )

    out = tmp_path / "reports"
    r = build_report(ev, tmp_path / "none.md", out, eval_overrides=["scale=test"])
    md = (out / "results.md").read_text()
    # no mlnav_dagger run: the first variant's trials are drawn
    drives = sorted(p.name for p in (out / "figures").glob("drive_*.png"))
    assert drives and all(d.startswith("drive_baseline_dagger_") for d in drives)
    assert "drive_baseline_dagger_best.png" in drives
    assert "No example drives" not in md and "not deterministic" not in md
    page = (out / "index.html").read_text()
    assert page.count("data:image/png;base64,") == 4 + len(drives) == len(r.figures)

    # without the evaluation's overrides the config is another: no drives, a note instead
    other = tmp_path / "other"
    build_report(ev, tmp_path / "none.md", other, drive_examples=True, drive_variant="sobel_dagger")
    md = (other / "results.md").read_text()
    assert "No example drives for `sobel_dagger`" in md and "eval_overrides" in md
    assert not list((other / "figures").glob("drive_*.png"))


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
    assert "mlnav_dagger_ff (MLNav†-FF) | oracle_dagger_ff (Oracle†-FF) |" in md
    assert "| ACE checks MLNav†-FF / Baseline | complex | 0.075 = 30.0 / 400 | ≤ 0.1 | PASS |" in md
    assert (
        "| ACE checks MLNav†-FF / Oracle†-FF | complex | 2.00 = 30.0 / 15.0 | ≤ 1.5 | MISS |" in md
    )
    assert len(r.targets) == 2 * 6 + 1  # two pairs × (3 targets × 2 classes) + safety
