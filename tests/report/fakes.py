"""Small evaluation folders and a models.md for the report's tests: trial rows written as
the Monte Carlo writes them, aggregated as it aggregates them."""

import json

from mlnav.sim.metrics import aggregate, bootstrap_unit
from mlnav.sim.montecarlo import json_safe, rows_to_csv

# The report's sections, in order: results first, provenance last.
REPORT_SECTIONS = [
    "Headline",
    "Targets",
    "Table I: closed-loop Monte Carlo evaluation",
    "Table II: heuristic models",
    "Table III: real terrain",
    "Figures",
    "Provenance",
]

MODELS_MD = """# Heuristic models (paper Table II)

| Model | Params | Val acc (%) ours / paper |
|---|---:|---:|
| unet | 1,234 | 80.1 / 85 |

Trained on **4** terrains.
"""


def trial(variant, cls, i, checks, success=True, ineff=5.0, violations=0):
    """One trials.csv row; every trial has 10 cycles, so cycle-pooled means are plain means.
    Trial ``i`` of a synthetic class is on terrain ``i``; of a real window (``dem:<name>``),
    pair ``i`` on the window (paired ratios resample terrains, or a window's pairs)."""
    outcome = "success" if success else ("safety_violation" if violations else "no_path")
    window = cls.removeprefix("dem:") if cls.startswith("dem:") else None
    return {
        "variant": variant,
        "trial_id": f"real-{window}-{i:02d}" if window else f"{cls}-{i:04d}-00",
        "terrain_name": window or cls,
        "terrain_class": cls,
        "terrain_index": 0 if window else i,
        "terrain_seed": 290000 + len(window) if window else 123 + i,
        "pair_index": i if window else 0,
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


def write_run(eval_dir, variant, rows, skipped=None):
    """``skipped``: a real-terrain suite's run (its windows pooled as class ``real``) with
    these skip records."""
    out = eval_dir / variant
    out.mkdir(parents=True)
    (out / "trials.csv").write_text(rows_to_csv(rows))
    unit = bootstrap_unit(fixed_terrain=skipped is not None)
    by_class = aggregate(rows, ci=True, unit=unit)
    pooled = aggregate(rows, key="variant", ci=True, unit=unit, strata="terrain_class")
    pooled = pooled.get(variant, {})
    if skipped is not None and rows:
        by_class["real"] = pooled
    agg = {
        "variant": variant,
        "experiment": variant,
        "trials": len(rows),
        "by_class": by_class,
        "all": pooled,
        **({"skipped": skipped} if skipped is not None else {}),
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


def skip_record(window, path="../shared/dem.tif"):
    return {
        "window": window,
        "terrain_class": f"dem:{window}",
        "path": path,
        "reason": f"skipped: {path} not found",
    }


def fake_real_eval_dir(tmp_path, skipped=()):
    """Table III's four variants on two windows (classes dem:gale_a, dem:gale_b, pooled real),
    every trial a success; ACE checks per cycle (gale_a | gale_b | real):
    baseline        280 = (300 + 260)/2 | 310 = (320 + 300)/2 | 295
    baseline_dagger 200                 | 200                 | 200
    mlnav_dagger     30 = (40 + 20)/2   |  29 = (30 + 28)/2   |  29.5
    oracle_dagger    25                 |  25                 |  25
    ``skipped``: windows recorded as skipped beside them."""
    ev = tmp_path / "eval_real"
    checks = {
        "baseline": (300, 260, 320, 300),
        "baseline_dagger": (200, 200, 200, 200),
        "mlnav_dagger": (40, 20, 30, 28),
        "oracle_dagger": (25, 25, 25, 25),
    }
    records = [skip_record(w) for w in skipped]
    for variant, (a0, a1, b0, b1) in checks.items():
        rows = [
            trial(variant, "dem:gale_a", 0, a0),
            trial(variant, "dem:gale_a", 1, a1),
            trial(variant, "dem:gale_b", 2, b0),
            trial(variant, "dem:gale_b", 3, b1),
        ]
        write_run(ev, variant, rows, skipped=records)
    return ev


def every_variant_eval_dir(tmp_path):
    """Every variant of the paper's Table I and the project's ablations, four trials each on
    both classes, with numbers of the widths a real run prints (long intervals)."""
    from mlnav.report.evaluations import PAPER_VARIANTS

    ev = tmp_path / "eval_all"
    for k, v in enumerate(PAPER_VARIANTS):
        rows = [
            trial(v, cls, i, 12.5 + 97.3 * i + 31.1 * k, success=i != 3, ineff=1.7 + 9.9 * i)
            for cls in ("benign", "complex")
            for i in range(4)
        ]
        write_run(ev, v, rows)
    return ev


def models_md_of_five_models():
    """models.md as pipelines.compare writes it, for five models."""
    from mlnav.report.table2 import format_markdown, table_note

    rows = [
        {
            "model": name,
            "params": 1_096_052 * (i + 1),
            "onnx_mb": 4.5 * (i + 1),
            "train_acc": 56.7,
            "val_acc": 76.8,
            "val_balanced_acc": 50.5,
            "val_auroc": 0.503,
            "val_f1_fail": 0.321,
            "ort1_ms": 17.7,
            "train_minutes": 12.3,
            "paper_size_mb": 130 if i != 1 else None,
            "paper_val_acc": 95.1 if i != 1 else None,
        }
        for i, name in enumerate(["U-Net", "U-Net + refiner", "SegNet", "DeepLabV3+", "PSPNet"])
    ]
    return format_markdown(rows, table_note(8))
