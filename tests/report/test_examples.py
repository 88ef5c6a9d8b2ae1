"""Example drives: the best, worst and a failed trial of a variant, re-driven from the
recorded seeds exactly as the Monte Carlo drove them, and drawn."""

from pathlib import Path

from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from mlnav.report.build import build_report
from mlnav.report.examples import compose_eval_config, pick_examples, pick_per_class
from mlnav.sim.montecarlo import config_fingerprint, evaluate
from mlnav.sim.runners import LocalRunner
from tests.report.fakes import trial
from tests.sim.test_montecarlo import eval_cfg

ROOT = Path(__file__).resolve().parents[2]


def test_compose_inside_a_running_hydra_app_keeps_its_state():
    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose_eval_config("sobel_dagger", ["scale=test"])
        assert GlobalHydra.instance().is_initialized()
    assert cfg["heuristic"]["kind"] == "sobel" and cfg["eval"]["n_terrains"] == 1


def test_the_examples_are_the_best_the_worst_success_and_a_safety_failure_first():
    rows = [
        trial("v", "benign", 0, 30, ineff=2.0),
        trial("v", "benign", 1, 10, ineff=9.0),  # fewest checks: best
        trial("v", "benign", 2, 50, ineff=20.0),  # highest inefficiency of the rest: worst
        trial("v", "complex", 0, 80, success=False),
        trial("v", "complex", 1, 90, success=False, violations=1),
    ]
    picked = [(kind, row["trial_id"]) for kind, row in pick_examples(rows)]
    assert picked == [
        ("best", "benign-0001-00"),
        ("worst", "benign-0002-00"),
        ("failure", "complex-0001-00"),
    ]


def test_one_example_per_class_its_best_success_else_a_failure():
    rows = [
        trial("v", "dem:a", 0, 30),
        trial("v", "dem:a", 1, 10),  # a's fewest checks
        trial("v", "dem:b", 2, 40, success=False),  # b has no success: its failure
        trial("v", "dem:c", 3, 20),
    ]
    picks = pick_per_class(rows)
    assert [(cls, row["pair_index"]) for cls, row in picks] == [
        ("dem:a", 1),
        ("dem:b", 2),
        ("dem:c", 3),
    ]


def test_example_drives_are_the_recorded_trials(tmp_path):
    """Real test-scale runs; the report re-drives their trials from the seeds and draws them."""
    ev = tmp_path / "eval"
    for variant in ("baseline_dagger", "sobel_dagger"):
        cfg = eval_cfg(ev, f"experiment={variant}", name=variant)
        evaluate(cfg, LocalRunner(1))
        # out_dir, dataset_dir and progress do not enter the fingerprint
        assert config_fingerprint(cfg) == config_fingerprint(
            compose_eval_config(variant, ["scale=test"])
        )

    out = tmp_path / "reports"
    readme = tmp_path / "README.md"
    readme.write_text("<!-- generated:begin headline -->\n<!-- generated:end headline -->\n")
    picture = tmp_path / "docs" / "images" / "drive.png"
    r = build_report(
        ev,
        tmp_path / "none.md",
        out,
        eval_overrides=["scale=test"],
        publish_to=[readme],
        drive_picture=picture,
    )
    md = (out / "results.md").read_text()
    # no mlnav_dagger run: the first variant's trials are drawn
    drives = sorted(p.name for p in (out / "figures").glob("drive_*.png"))
    assert drives and all(d.startswith("drive_baseline_dagger_") for d in drives)
    assert "drive_baseline_dagger_best.png" in drives
    assert "No example drives" not in md and "not deterministic" not in md
    page = (out / "index.html").read_text()
    assert page.count("data:image/png;base64,") == 4 + len(drives) == len(r.figures)
    # publishing copies the first drive to the README's picture
    assert picture.read_bytes() == (out / "figures" / "drive_baseline_dagger_best.png").read_bytes()

    # without the evaluation's overrides the config is another: no drives, a note instead
    other = tmp_path / "other"
    build_report(ev, tmp_path / "none.md", other, drive_examples=True, drive_variant="sobel_dagger")
    md = (other / "results.md").read_text()
    assert "No example drives for `sobel_dagger`" in md and "eval_overrides" in md
    assert not list((other / "figures").glob("drive_*.png"))
