"""Monte Carlo evaluation (paper Table I): many closed-loop drives of one planner variant.

A run is a list of :class:`TrialSpec` (terrain × start/goal pair), planned from the ``eval``
config alone, so every variant evaluated with the same ``eval`` section drives the same
terrains and the same start/goal pairs. Synthetic test terrains draw their seeds from
``eval.seed``, and :func:`check_disjoint_from_training` proves they are none of the training
dataset's terrain seeds (from the dataset config, and from the dataset's ``index.json`` when
present). Real terrains (``terrain=dem``, the windows of ``terrain=real``) are never in a
training dataset; each window of the real-terrain suite is its own terrain class
``dem:<name>``, and the aggregates pool them as class ``real``. With
``eval.skip_missing_terrain=true`` a window whose file is absent is not run and is recorded
in ``aggregate.json``'s ``skipped``; by default a missing file is an error.

Each finished trial is one JSON file under ``<out_dir>/trials/`` (written to a temporary
file, then renamed), so a killed run resumes where it stopped: finished trials are skipped,
none is run twice, and nothing half-written is ever read. At the end the run writes
``trials.csv`` (one row per trial) and ``aggregate.json`` (per terrain class, with 95 %
confidence intervals), both atomically.

Execution backends (:mod:`mlnav.sim.runners`) only decide *where* :class:`TrialWorker.run`
executes: a trial's result depends on its spec and the config alone.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mlnav.config import as_dict
from mlnav.grid import Grid, Pose
from mlnav.io import file_sha256, write_atomic
from mlnav.runs import claim_run_dir, code_version, fingerprint, release_run_dir, source_hash
from mlnav.sim.metrics import NO_START
from mlnav.terrain.seeds import dataset_terrain_seed, eval_terrain_seed

# The code a trial's result depends on (its hash is part of the run's fingerprint).
TRIAL_CODE = (
    "ace",
    "perception",
    "planner",
    "sim",
    "terrain",
    "grid.py",
    "config.py",
    "heuristic_contract.py",
)
# The row of a trial whose terrain has no start/goal pair the rover can stand on.
NO_START_ROW = {
    "start_x": float("nan"),
    "start_y": float("nan"),
    "start_psi": float("nan"),
    "goal_x": float("nan"),
    "goal_y": float("nan"),
    "outcome": NO_START,
    "success": False,
    "safety_violations": 0,
    "cycles": 0,
}
# Terrain sources of real elevation data: never in a training dataset.
REAL_TERRAINS = ("dem", "real")
# Fields of a trial row that differ between identical runs: wall-clock timings, and the
# trials the runner ran at once beside it (``parallelism``, kept in the trial's JSON record).
TIMING_FIELDS = ("wall_s", "planning_ms_per_cycle", "terrain_s", "parallelism")
CSV_FIELDS = (
    "variant",
    "trial_id",
    "terrain_name",
    "terrain_class",
    "terrain_index",
    "terrain_seed",
    "pair_index",
    "slope_deg",
    "k",
    "start_x",
    "start_y",
    "start_psi",
    "goal_x",
    "goal_y",
    "outcome",
    "success",
    "safety_violations",
    "cycles",
    "driven_m",
    "straight_m",
    "path_inefficiency_pct",
    "ace_checks_per_cycle",
    "execution_checks_per_cycle",
    "overthink_rate_pct",
    "paths_evaluated_per_cycle",
    "first_pass_rank_mean",
    "heuristic_fallbacks",
    "slip_mean_pct",
    "slip_max_pct",
    "drift_max_m",
    "planning_ms_per_cycle",
    "terrain_s",
    "wall_s",
)


@dataclass(frozen=True)
class TrialSpec:
    """One drive to run: which terrain, which start/goal pair (drawn from ``pair_seed``)."""

    trial_id: str
    terrain_name: str  # a preset name (benign, complex, ...), "dem", or a real window's name
    terrain_index: int  # of the preset's terrains, or of the real suite's windows
    terrain_seed: int  # a real window's: its seed (rock draw and pairs)
    pair_index: int
    pair_seed: int


def _pair_seed(terrain_seed: int, pair: int) -> int:
    return int(
        np.random.SeedSequence([terrain_seed, pair, 11]).generate_state(1, np.uint64)[0] >> 1
    )


def plan_trials(cfg: Mapping[str, Any]) -> list[TrialSpec]:
    """The trials of an evaluation config (``terrain`` and ``eval`` sections)."""
    ev, terrain = cfg["eval"], cfg["terrain"]
    if terrain["name"] == "real":
        return _real_trials(terrain, ev.get("real_pairs_per_window"))
    names = list(terrain["presets"]) if terrain["name"] == "suite" else [terrain["name"]]
    n_terrains = 1 if terrain["name"] == "dem" else int(ev["n_terrains"])
    n_pairs = len(ev["pairs"]) if ev.get("pairs") else int(ev["pairs_per_terrain"])
    if n_terrains < 1 or n_pairs < 1:
        raise ValueError(
            f"eval.n_terrains ({n_terrains}) and eval.pairs_per_terrain ({n_pairs}) must be >= 1"
        )
    specs = []
    for name in names:
        for i in range(n_terrains):
            seed = eval_terrain_seed(int(ev["seed"]), name, i)
            for p in range(n_pairs):
                specs.append(
                    TrialSpec(f"{name}-{i:04d}-{p:02d}", name, i, seed, p, _pair_seed(seed, p))
                )
    return specs


def _real_trials(suite: Mapping[str, Any], at_most: int | None = None) -> list[TrialSpec]:
    """The trials of the real-terrain suite: ``real-<window>-<pair>`` for each window's pairs,
    the first ``at_most`` of them (``eval.real_pairs_per_window``; None: all)."""
    from mlnav.terrain.real import suite_windows

    if at_most is not None and int(at_most) < 1:
        raise ValueError(f"eval.real_pairs_per_window must be >= 1 or null, got {at_most!r}")
    specs = []
    for i, window in enumerate(suite_windows(suite)):
        seed = int(window["seed"])
        n_pairs = len(window["pairs"]) if window.get("pairs") else int(window["n_pairs"])
        n_pairs = n_pairs if at_most is None else min(n_pairs, int(at_most))
        for p in range(n_pairs):
            tid = f"real-{window['name']}-{p:02d}"
            specs.append(TrialSpec(tid, window["name"], i, seed, p, _pair_seed(seed, p)))
    return specs


def explicit_pairs(spec: TrialSpec, cfg: Mapping[str, Any]) -> list[Any] | None:
    """The given start/goal pairs of a trial's terrain (``[[sx, sy, spsi, gx, gy], ...]``):
    a real window's ``pairs``, else ``eval.pairs``; None where they are sampled."""
    if cfg["terrain"]["name"] == "real":
        return cfg["terrain"]["windows"][spec.terrain_index].get("pairs") or None
    return cfg["eval"].get("pairs") or None


def training_terrain_seeds(cfg: Mapping[str, Any]) -> set[int]:
    """Terrain seeds of the training dataset: from its config and from its ``index.json``."""
    seeds: set[int] = set()
    ds = cfg.get("dataset")
    if ds:
        base = int(ds["seed"])
        seeds |= {dataset_terrain_seed(base, i) for i in range(int(ds["n_terrains"]))}
    index = Path(cfg["eval"].get("dataset_dir") or "") / "index.json"
    if cfg["eval"].get("dataset_dir") and index.is_file():
        seeds |= {int(s) for s in json.loads(index.read_text()).get("terrain_seeds", [])}
    return seeds


def check_disjoint_from_training(specs: Iterable[TrialSpec], cfg: Mapping[str, Any]) -> int:
    """Raise if a test terrain reuses a training terrain seed; returns how many were checked."""
    train = training_terrain_seeds(cfg)
    specs = [] if cfg["terrain"]["name"] in REAL_TERRAINS else list(specs)
    shared = sorted({s.terrain_seed for s in specs} & train)
    if shared:
        raise ValueError(
            f"{len(shared)} test terrain seed(s) are also training terrain seeds (e.g. "
            f"{shared[0]}): the evaluation would drive on terrains the heuristic was trained on; "
            "choose another eval.seed"
        )
    return len(train)


# --- terrains ---------------------------------------------------------------------------------
def load_truth(spec: TrialSpec, cfg: Mapping[str, Any]) -> tuple[Grid, dict[str, Any]]:
    """The ground-truth terrain of a trial and a summary of what was drawn (class, slope, k)."""
    terrain = cfg["terrain"]
    if terrain["name"] == "real":
        from mlnav.terrain.real import load_window_truth

        return load_window_truth(terrain, spec.terrain_index)
    if terrain["name"] == "dem":
        from mlnav.terrain.dem import dem_summary, load_dem_truth

        return load_dem_truth(terrain), dem_summary(terrain)
    from mlnav.terrain.synthetic import generate_terrain, load_preset

    overrides = {"size_m": float(cfg["eval"]["terrain_size_m"])}
    if terrain.get("resolution") is not None:
        overrides["resolution"] = float(terrain["resolution"])
    t = generate_terrain(load_preset(spec.terrain_name, **overrides), spec.terrain_seed)
    m = t.meta
    return t.grid, {"terrain_class": m.terrain_class, "slope_deg": m.slope_deg, "k": m.k}


# --- one trial --------------------------------------------------------------------------------
class TrialWorker:
    """Runs trials of one variant: holds its planner (and ONNX Runtime session) and the last
    terrain, so a worker builds each only once."""

    def __init__(self, cfg: Mapping[str, Any]):
        self.cfg = as_dict(cfg, "evaluate")
        self._planner = None
        self._terrain: tuple[tuple[str, int], Grid, dict[str, Any], Any] | None = None

    def planner(self, resolution: float):
        if self._planner is None:
            from mlnav.sim.drive import build_planner

            self._planner = build_planner(self.cfg, resolution)
        return self._planner

    def drive(self, spec: TrialSpec) -> tuple[Any, Any, Grid, dict[str, Any]]:
        """Drive trial ``spec``; returns (TrialResult, planner, truth, row). The result depends
        only on the spec and the config (terrain, start/goal and noise seeds come from it)."""
        from mlnav.perception import PerceptionConfig
        from mlnav.sim.closed_loop import SimParams, run_trial
        from mlnav.sim.drive import NoStartError, passes_on_first_map, sample_start_goal
        from mlnav.sim.truth import TruthChecker

        cfg, ev = self.cfg, self.cfg["eval"]
        t0 = time.perf_counter()
        key = (spec.terrain_name, spec.terrain_seed)
        if self._terrain is None or self._terrain[0] != key:
            truth, meta = load_truth(spec, cfg)
            ace = self.planner(truth.resolution).ace
            self._terrain = (key, truth, meta, TruthChecker(truth, ace.rover))
        _, truth, meta, checker = self._terrain
        planner = self.planner(truth.resolution)
        terrain_s = time.perf_counter() - t0
        rng = np.random.default_rng(spec.pair_seed)
        perception, sim = PerceptionConfig.from_config(cfg["perception"]), SimParams(**cfg["sim"])
        trial_seed = np.random.SeedSequence([spec.pair_seed, 13])
        pairs = explicit_pairs(spec, cfg)
        if pairs:
            sx, sy, spsi, gx, gy = (float(v) for v in pairs[spec.pair_index])
            start, goal = Pose(sx, sy, spsi), (gx, gy)
        else:
            try:
                start, goal = sample_start_goal(
                    truth,
                    planner.ace,
                    rng,
                    float(ev["min_distance_m"]),
                    float(ev["max_distance_m"]),
                    float(ev["edge_margin_m"]),
                    passes_on_first_map(
                        truth, planner.ace, perception, sim, np.random.default_rng(trial_seed)
                    ),
                )
            except NoStartError:
                # Nowhere to stand (a steep rock field): no trial, the same for every variant
                # (the draw depends on the terrain and ACE only); aggregates leave it out.
                row = {"variant": ev["name"], **asdict(spec), **meta, **NO_START_ROW}
                row["terrain_s"] = terrain_s
                row["wall_s"] = time.perf_counter() - t0
                return None, planner, truth, row
        planner.heuristic.clear_cache()
        trial = run_trial(
            truth,
            start,
            goal,
            planner,
            perception,
            np.random.default_rng(trial_seed),
            sim,
            truth_checker=checker,
        )
        row = {
            "variant": ev["name"],
            **asdict(spec),
            **meta,
            "start_x": start.x,
            "start_y": start.y,
            "start_psi": start.psi,
            "goal_x": goal[0],
            "goal_y": goal[1],
            **trial.metrics(),
            "terrain_s": terrain_s,
        }
        row["wall_s"] = time.perf_counter() - t0
        return trial, planner, truth, row

    def run(self, spec: TrialSpec) -> dict[str, Any]:
        """The row of trial ``spec`` (what the Monte Carlo stores)."""
        return self.drive(spec)[3]


# --- storage ----------------------------------------------------------------------------------
def json_safe(value: Any) -> Any:
    """``value`` with NaN/inf floats as None (strict JSON, as DVC and browsers read it)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


def config_fingerprint(cfg: Mapping[str, Any]) -> str:
    """Hash of what decides a trial's result (variant, rover, ACE, sim, eval plan)."""
    keep = {
        k: cfg.get(k)
        for k in ("terrain", "rover", "ace", "perception", "tree", "planner", "heuristic")
    }
    keep["search"], keep["sim"] = cfg.get("search"), cfg.get("sim")
    ev = dict(cfg["eval"])
    for k in ("out_dir", "progress", "dataset_dir", "name", "on_config_change",
              "skip_missing_terrain"):  # fmt: skip
        ev.pop(k, None)
    keep["eval"] = ev
    keep["code"] = source_hash(*TRIAL_CODE)
    # A learned heuristic is its file: retrained weights under the same path are a new config.
    from mlnav.sim.drive import learned_model

    model = learned_model(cfg)
    if model is not None and model.is_file():
        keep["model_sha256"] = file_sha256(model)
    return fingerprint(keep)


class TrialStore:
    """``<out_dir>/trials/<trial_id>.json``: the finished trials of one run (resumable).

    The folder is claimed for one configuration (:func:`mlnav.runs.claim_run_dir`): trials
    of another are refused, or discarded with ``eval.on_config_change=restart``. A run that
    stores no trial gives its claim back (:meth:`release`).
    """

    def __init__(self, out_dir: str | Path, fingerprint: str, on_config_change: str = "error"):
        self.out_dir = Path(out_dir)
        claim_run_dir(self.out_dir, fingerprint, on_config_change, key="eval.on_config_change")
        self.trials_dir = self.out_dir / "trials"
        self.trials_dir.mkdir(parents=True, exist_ok=True)

    def release(self) -> None:
        """Unclaim the folder if it holds no trial (the run failed before its first one)."""
        if not self.done():
            shutil.rmtree(self.trials_dir, ignore_errors=True)  # empty, or a temp file
            release_run_dir(self.out_dir)

    def done(self) -> set[str]:
        return {p.stem for p in self.trials_dir.glob("*.json")}

    def save(self, row: Mapping[str, Any]) -> None:
        write_atomic(self.trials_dir / f"{row['trial_id']}.json", json.dumps(row, default=float))

    def rows(self, specs: Iterable[TrialSpec]) -> list[dict[str, Any]]:
        return [json.loads((self.trials_dir / f"{s.trial_id}.json").read_text()) for s in specs]


def rows_to_csv(rows: Iterable[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k) for k in CSV_FIELDS})
    return buf.getvalue()


def read_trials_csv(path: str | Path) -> list[dict[str, Any]]:
    """Rows of a ``trials.csv`` with numbers and booleans parsed back."""

    def parse(v: str) -> Any:
        if v in ("True", "False"):
            return v == "True"
        try:
            f = float(v)
        except ValueError:
            return v
        return int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f

    with open(path, newline="") as f:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(f)]


def sittings_wall_s(rows: Sequence[Mapping[str, Any]]) -> float:
    """Seconds the trials took over every sitting of a run: each trial's time over the trials
    its runner ran at once (a lower bound: pool start-up and the last trials' tail are not
    in it); NaN when a trial does not say how many ran beside it."""
    if not rows or any(not r.get("parallelism") for r in rows):
        return math.nan
    return float(sum(float(r.get("wall_s") or 0.0) / int(r["parallelism"]) for r in rows))


# --- the run ----------------------------------------------------------------------------------
@dataclass
class EvalSummary:
    out_dir: Path
    n_trials: int
    n_run: int  # trials run by this call (the others were already done)
    aggregate: dict[str, Any]
    wall_s: float


def aggregate_of_run(
    cfg: Mapping[str, Any],
    rows: list[dict[str, Any]],
    skipped: Sequence[Mapping[str, str]] = (),
) -> dict[str, Any]:
    """``aggregate.json`` of a finished run (without its ``run`` timings): per terrain class
    and overall, with 95 % confidence intervals, and the config that decides the figures.
    The real-terrain suite adds the class ``real`` (all its windows pooled, when any ran) and
    ``skipped``: the windows not run (:func:`mlnav.terrain.real.missing_windows`)."""
    from mlnav.sim.drive import model_provenance
    from mlnav.sim.metrics import aggregate, bootstrap_unit

    real = cfg["terrain"]["name"] == "real"
    unit = bootstrap_unit(fixed_terrain=cfg["terrain"]["name"] in REAL_TERRAINS)
    by_class = aggregate(rows, ci=True, unit=unit)
    pooled = aggregate(rows, key="variant", ci=True, unit=unit, strata="terrain_class")
    pooled = pooled.get(cfg["eval"]["name"], {})
    if real and rows:
        by_class["real"] = pooled
    return {
        "variant": cfg["eval"]["name"],
        "experiment": cfg.get("experiment_name"),
        "trials": len(rows),
        "by_class": by_class,
        "all": pooled,
        **({"skipped": [dict(s) for s in skipped]} if real else {}),
        "config": {
            "tree": (cfg.get("tree") or {}).get("name"),
            "heuristic": (cfg.get("heuristic") or {}).get("kind"),
            "alpha": cfg["planner"].get("alpha"),
            "beta": cfg["planner"].get("beta"),
            "min_ace_checks": (cfg.get("search") or {}).get("min_ace_checks"),
            "fingerprint": config_fingerprint(cfg),
            "code_version": code_version(),
            **model_provenance(cfg),
        },
    }


def _skipped_windows(cfg: Mapping[str, Any]) -> list[tuple[int, dict[str, str]]]:
    """(window index, skip record) of the real-terrain windows whose file is absent, when
    ``eval.skip_missing_terrain`` is set; none otherwise (a missing file is then an error)."""
    if cfg["terrain"]["name"] != "real" or not cfg["eval"].get("skip_missing_terrain"):
        return []
    from mlnav.terrain.real import missing_windows, suite_windows

    index = {str(w["name"]): i for i, w in enumerate(suite_windows(cfg["terrain"]))}
    return [(index[m["window"]], m) for m in missing_windows(cfg["terrain"])]


def evaluate(
    cfg: Mapping[str, Any],
    runner: Any = None,
    progress: Callable[[int, int], None] | None = None,
) -> EvalSummary:
    """Run (or resume) the Monte Carlo trials of ``cfg``; write trials.csv and aggregate.json."""
    from mlnav.sim.runners import make_runner

    t0 = time.perf_counter()
    cfg = as_dict(cfg, "evaluate")
    specs = plan_trials(cfg)
    check_disjoint_from_training(specs, cfg)
    skipped = _skipped_windows(cfg)
    specs = [s for s in specs if s.terrain_index not in {i for i, _ in skipped}]
    # A bad file or window fails here, before any worker.
    if cfg["terrain"]["name"] == "dem":
        from mlnav.terrain.dem import load_dem_truth

        load_dem_truth(cfg["terrain"])
    if cfg["terrain"]["name"] == "real":
        from mlnav.terrain.real import load_window_truth

        for i in sorted({s.terrain_index for s in specs}):
            load_window_truth(cfg["terrain"], i)
    runner = runner or make_runner(cfg.get("runner") or {"kind": "local", "workers": 1})
    store = TrialStore(
        cfg["eval"]["out_dir"],
        config_fingerprint(cfg),
        cfg["eval"].get("on_config_change", "error"),
    )
    done = store.done()
    todo = [s for s in specs if s.trial_id not in done]
    bar = None
    if cfg["eval"].get("progress", True) and todo:
        from tqdm import tqdm

        bar = tqdm(
            total=len(specs),
            initial=len(specs) - len(todo),
            desc=f"eval {cfg['eval']['name']}",
            unit="trial",
        )
    n = 0
    try:
        for row in runner.map(todo, cfg, TrialWorker):
            row["parallelism"] = getattr(runner, "parallelism", None) or None
            store.save(row)
            n += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{row['trial_id']}: {row['outcome']}")
            if progress is not None:
                progress(len(specs) - len(todo) + n, len(specs))
    except BaseException:
        # Failed before its first trial (e.g. a corrupt model file): the folder holds nothing
        # of this config, so the fixed rerun must not find it claimed.
        store.release()
        raise
    finally:
        if bar is not None:
            bar.close()
    rows = store.rows(specs)
    out = Path(cfg["eval"]["out_dir"])
    write_atomic(out / "trials.csv", rows_to_csv(rows))
    agg = aggregate_of_run(cfg, rows, [record for _, record in skipped])
    # This call's wall time (a resumed run's covers only the trials it ran), the runner and
    # the trials it ran at once.
    agg["run"] = {
        "wall_s": time.perf_counter() - t0,
        "trials_run": n,
        "runner": cfg.get("runner"),
        "parallelism": getattr(runner, "parallelism", None) or None,
        "trial_wall_s_sum": float(sum(r.get("wall_s") or 0.0 for r in rows)),
        "sittings_wall_s": sittings_wall_s(rows),
    }
    write_atomic(out / "aggregate.json", json.dumps(json_safe(agg), indent=2, default=float))
    return EvalSummary(out, len(rows), n, agg, agg["run"]["wall_s"])
