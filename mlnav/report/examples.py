"""Example drives of an evaluated variant: its best success, its worst success and a
failure, driven again from the recorded seeds exactly as the Monte Carlo drove them, and
drawn (:func:`mlnav.report.drives.plot_drive`)."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mlnav.report.document import Image
from mlnav.report.evaluations import VariantRun, fmt

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


def compose_eval_config(experiment: str, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """The ``conf/evaluate.yaml`` config of ``experiment`` (plus ``overrides``), resolved.

    Works inside a running ``@hydra.main`` app too: its global Hydra state is set aside and
    put back afterwards.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.initialize import get_gh_backup, restore_gh_from_backup
    from omegaconf import OmegaConf

    backup = get_gh_backup()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            cfg = compose("evaluate", overrides=[f"experiment={experiment}", *overrides])
    finally:
        restore_gh_from_backup(backup)
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


def _value(r: Mapping[str, Any], k: str) -> float:
    v = r.get(k)
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else float("nan")


def pick_examples(trials: Sequence[Mapping[str, Any]]) -> list[tuple[str, Mapping[str, Any]]]:
    """(kind, row): the best success (fewest ACE checks per cycle), the worst success (highest
    path inefficiency, else most checks) and a failure (a safety violation first)."""
    ok = [r for r in trials if r.get("success") is True]
    out: list[tuple[str, Mapping[str, Any]]] = []
    ranked = [r for r in ok if math.isfinite(_value(r, "ace_checks_per_cycle"))]
    if ranked:
        best = min(ranked, key=lambda r: _value(r, "ace_checks_per_cycle"))
        out.append(("best", best))
        rest = [r for r in ok if r is not best]
        ineff = [r for r in rest if math.isfinite(_value(r, "path_inefficiency_pct"))]
        checks = [r for r in rest if math.isfinite(_value(r, "ace_checks_per_cycle"))]
        if ineff:
            out.append(("worst", max(ineff, key=lambda r: _value(r, "path_inefficiency_pct"))))
        elif checks:
            out.append(("worst", max(checks, key=lambda r: _value(r, "ace_checks_per_cycle"))))
    failed = [r for r in trials if r.get("success") is not True]
    if failed:
        failed.sort(key=lambda r: r.get("outcome") != "safety_violation")
        out.append(("failure", failed[0]))
    return out


def rerun_trial(cfg: Mapping[str, Any], spec: Any) -> tuple[Any, Any, Any]:
    """Drive the trial ``spec`` again exactly as the Monte Carlo did
    (:meth:`mlnav.sim.montecarlo.TrialWorker.drive`), keeping what it draws:
    (trial, planner, truth)."""
    from mlnav.sim.montecarlo import TrialWorker

    trial, planner, truth, _ = TrialWorker(cfg).drive(spec)
    return trial, planner, truth


def _spec_of(row: Mapping[str, Any], specs: Mapping[str, Any]) -> Any:
    from mlnav.sim.montecarlo import TrialSpec, _pair_seed

    spec = specs.get(str(row["trial_id"]))
    if spec is not None:
        return spec
    seed, pair = int(row["terrain_seed"]), int(row["pair_index"])
    return TrialSpec(
        str(row["trial_id"]),
        str(row["terrain_name"]),
        int(row["terrain_index"]),
        seed,
        pair,
        _pair_seed(seed, pair),
    )


def _same_drive(row: Mapping[str, Any], m: Mapping[str, Any]) -> bool:
    a, b = float(row["ace_checks_per_cycle"]), float(m["ace_checks_per_cycle"])
    same_checks = (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9)
    return row["outcome"] == m["outcome"] and int(row["cycles"]) == m["cycles"] and same_checks


def recorded_config(run: VariantRun, overrides: Sequence[str]) -> tuple[dict | None, str]:
    """(the run's evaluation config, "") composed from its experiment and ``overrides``, or
    (None, why not) when composing fails or its fingerprint differs from the run's: then the
    drives would not be the recorded ones."""
    from hydra.errors import HydraException

    from mlnav.sim.montecarlo import config_fingerprint

    experiment = run.aggregate.get("experiment") or run.name
    try:
        cfg = compose_eval_config(str(experiment), overrides)
    except HydraException as e:
        return None, f"No example drives: composing `experiment={experiment}` failed: {e}"
    fp, recorded = config_fingerprint(cfg), run.config.get("fingerprint")
    if fp == recorded:
        return cfg, ""
    shown = " ".join(overrides) or "(none)"
    return None, (
        f"No example drives for `{run.name}`: the config composed from "
        f"`experiment={experiment}` and eval_overrides {shown} has fingerprint `{fp}`, the "
        f"run's is `{recorded}`: the config or the mlnav code differ from the evaluation's, so "
        "the drives would not be the recorded ones. Pass the evaluation's overrides "
        "(`'eval_overrides=[\"scale=test\"]'`) and report with the code that evaluated."
    )


def _drive_title(run: VariantRun, kind: str, row: Mapping[str, Any], m: Mapping) -> str:
    label = run.label if kind == row["terrain_class"] else f"{run.label} {kind}"
    return (
        f"{label}: {row['trial_id']} ({row['terrain_class']}), {m['outcome']}, "
        f"{m['driven_m']:.1f} m driven of {m['straight_m']:.1f} m, "
        f"{m['ace_checks_per_cycle']:.0f} ACE checks/cycle"
    )


def _not_recorded(row: Mapping[str, Any], m: Mapping[str, Any]) -> str:
    return (
        f"The re-driven {row['trial_id']} differs from the recorded trial "
        f"({m['outcome']}, {m['cycles']} cycles, {fmt(m['ace_checks_per_cycle'])} "
        f"checks/cycle; recorded {row['outcome']}, {row['cycles']} cycles, "
        f"{fmt(float(row['ace_checks_per_cycle']))}): the drive is not deterministic."
    )


def pick_per_class(trials: Sequence[Mapping[str, Any]]) -> list[tuple[str, Mapping[str, Any]]]:
    """(terrain class, row): one trial of each class, its first :func:`pick_examples` (the
    best success, else a failure); classes in their order in ``trials``."""
    by: dict[str, list[Mapping[str, Any]]] = {}
    for r in trials:
        by.setdefault(str(r["terrain_class"]), []).append(r)
    return [(cls, picks[0][1]) for cls, rows in by.items() if (picks := pick_examples(rows))]


def draw_examples(
    run: VariantRun,
    overrides: Sequence[str],
    fig_dir: Path,
    picks: Sequence[tuple[str, Mapping[str, Any]]] | None = None,
    prefix: str = "drive",
) -> tuple[list[Image], list[str]]:
    """Re-drive the example trials of ``run`` and draw them as
    ``fig_dir/<prefix>_<run>_<kind>.png``; returns (pictures, notes).

    ``picks``: (kind, trials.csv row) to draw, by default :func:`pick_examples` (kind: best,
    worst, failure). The config is composed from the run's experiment and ``overrides``; when
    its fingerprint differs from the run's, the drives would not be the recorded ones, so
    none is drawn.
    """
    from mlnav.report.drives import plot_drive
    from mlnav.sim.montecarlo import plan_trials

    if not run.trials:
        return [], [f"No example drives: {run.folder}/trials.csv is missing."]
    cfg, why = recorded_config(run, overrides)
    if cfg is None:
        return [], [why]
    specs = {s.trial_id: s for s in plan_trials(cfg)}
    images, notes = [], []
    for kind, row in pick_examples(run.trials) if picks is None else picks:
        try:
            trial, planner, truth = rerun_trial(cfg, _spec_of(row, specs))
        except (OSError, ValueError) as e:
            notes.append(f"No {kind} drive of `{run.name}` ({row['trial_id']}): {e}")
            continue
        m = trial.metrics()
        title = _drive_title(run, kind, row, m)
        stem = re.sub(r"[^A-Za-z0-9_-]", "_", f"{prefix}_{run.name}_{kind}")
        png = plot_drive(trial, planner, truth, title, fig_dir / f"{stem}.png")
        images.append(Image(png, title))
        if not _same_drive(row, m):
            notes.append(_not_recorded(row, m))
    if not images and not notes:
        notes.append(f"No example drives: `{run.name}` has no trials to draw.")
    return images, notes
