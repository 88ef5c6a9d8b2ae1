"""Generate the ACE-map dataset: terrains → rover poses → perceived maps → 8-heading ACE labels.

For each terrain (seeded, reproducible) we draw rover poses where the rover could stand, let
the rover perceive the terrain from there (range, occlusion from the mast, noise:
:mod:`mlnav.perception`, the module the simulator uses), crop the rover-centric map that
covers the whole path tree, and label it with the ACE map computed *on the perceived map* —
what the planner's ACE would say, which is what the heuristic must predict.

Work is split into shards of whole terrains; a local process pool fills them. A shard is
written to a temp file and renamed, so after a kill the finished shards are kept, no partial
shard is visible, and a rerun does only the missing ones. ``index.json`` is written last.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from mlnav.ace import ACE_VERSION
from mlnav.ace.ace import Ace, AceParams
from mlnav.ace.rover import rover_from_config
from mlnav.config import as_dict, check_keys
from mlnav.data import schema
from mlnav.grid import CEILING_LAYER, VARIANCE_LAYER, Grid, Pose
from mlnav.io import write_json_atomic
from mlnav.perception import MAP_FUSION, PerceptionConfig, fuse, perceive
from mlnav.runs import CONFIG_CHANGE_POLICIES, code_version, fingerprint, source_hash
from mlnav.terrain.seeds import dataset_terrain_seed
from mlnav.terrain.synthetic import Terrain, generate_terrain, spec_from_config
from mlnav.workers import init_worker, sigint_ignored, stop_executor


class DatasetConfigError(ValueError):
    """A dataset config value is inconsistent; the message says which and how to fix it."""


@dataclass(frozen=True)
class DatasetSpec:
    """Validated ``dataset`` config group (see ``conf/dataset/default.yaml``)."""

    out_dir: str = "data/dataset"
    seed: int = 0
    n_terrains: int = 24
    n_pairs: int = 192
    n_val_pairs: int = 40
    crop_size: int = 320
    min_crop_m: float = 15.0
    edge_margin_m: float = 10.0
    pose_tries: int = 30
    approach_views_m: tuple[float, ...] = (2.0,)
    approach_view_range_m: float = 5.0
    pairs_per_shard: int = 32
    workers: int = 2
    compression: str = "lzf"
    on_config_change: str = "error"  # shards of another config: error, or restart (delete them)

    @staticmethod
    def from_config(cfg: Mapping[str, Any], resolution: float) -> DatasetSpec:
        cfg = as_dict(cfg, "dataset")
        check_keys(cfg, DatasetSpec.__dataclass_fields__, "dataset")
        cfg.pop("_target_", None)
        if "approach_views_m" in cfg:
            views = cfg["approach_views_m"]
            if not all(isinstance(v, int | float) and v > 0 for v in views):
                raise DatasetConfigError(
                    f"dataset.approach_views_m must list positive distances (m), got {views}"
                )
            cfg["approach_views_m"] = tuple(float(v) for v in views)
        spec = DatasetSpec(**cfg)
        for key in ("n_terrains", "n_pairs", "crop_size", "pairs_per_shard", "pose_tries"):
            if int(getattr(spec, key)) < 1:
                raise DatasetConfigError(f"dataset.{key} must be >= 1, got {getattr(spec, key)}")
        if not 0 <= spec.n_val_pairs < spec.n_pairs:
            raise DatasetConfigError(
                f"dataset.n_val_pairs={spec.n_val_pairs} must be in [0, n_pairs={spec.n_pairs})"
            )
        if spec.n_pairs < spec.n_terrains:
            raise DatasetConfigError(
                f"dataset.n_pairs={spec.n_pairs} < n_terrains={spec.n_terrains}: every terrain "
                "needs at least one pair; lower n_terrains or raise n_pairs"
            )
        if spec.n_val_pairs and _n_val_terrains(spec) in (0, spec.n_terrains):
            raise DatasetConfigError(
                f"dataset: {spec.n_terrains} terrains cannot hold a train and a val split of "
                f"{spec.n_pairs - spec.n_val_pairs}/{spec.n_val_pairs} pairs; add terrains"
            )
        if spec.crop_size * resolution < spec.min_crop_m - 1e-9:
            need = math.ceil(spec.min_crop_m / resolution / 32) * 32
            raise DatasetConfigError(
                f"dataset.crop_size={spec.crop_size} cells × {resolution} m = "
                f"{spec.crop_size * resolution:.2f} m does not cover the path tree "
                f"(min_crop_m={spec.min_crop_m}); use crop_size={need}"
            )
        if spec.on_config_change not in CONFIG_CHANGE_POLICIES:
            raise DatasetConfigError(
                f"dataset.on_config_change={spec.on_config_change!r}: use one of "
                f"{', '.join(CONFIG_CHANGE_POLICIES)}"
            )
        if spec.compression not in ("lzf", "gzip", ""):
            raise DatasetConfigError(
                f"dataset.compression must be 'lzf', 'gzip' or '', got {spec.compression!r}"
            )
        return spec


@dataclass(frozen=True)
class TerrainJob:
    index: int
    seed: int
    split: str
    n_pairs: int


@dataclass(frozen=True)
class ShardJob:
    split: str
    index: int
    terrains: tuple[TerrainJob, ...]

    @property
    def n_pairs(self) -> int:
        return sum(t.n_pairs for t in self.terrains)

    def path(self, root: Path) -> Path:
        return Path(root) / self.split / f"shard-{self.index:05d}.h5"


def _n_val_terrains(spec: DatasetSpec) -> int:
    if spec.n_val_pairs == 0:
        return 0
    return max(1, round(spec.n_terrains * spec.n_val_pairs / spec.n_pairs))


def _spread(n_items: int, n_bins: int) -> list[int]:
    """``n_items`` spread over ``n_bins`` as evenly as possible (first bins get the extra)."""
    q, r = divmod(n_items, n_bins)
    return [q + (i < r) for i in range(n_bins)]


def plan_dataset(spec: DatasetSpec) -> list[ShardJob]:
    """Which terrain goes to which split and shard, and how many pairs it yields.

    Validation terrains are a seeded random subset: no terrain is in both splits. Pair counts
    are exact: ``n_val_pairs`` in val, the rest in train.
    """
    order = np.random.default_rng(spec.seed).permutation(spec.n_terrains)
    n_val = _n_val_terrains(spec)
    splits = {"val": sorted(order[:n_val].tolist()), "train": sorted(order[n_val:].tolist())}
    pairs = {"val": spec.n_val_pairs, "train": spec.n_pairs - spec.n_val_pairs}
    shards: list[ShardJob] = []
    for split in schema.SPLITS:
        idx = splits[split]
        if not idx:
            continue
        counts = _spread(pairs[split], len(idx))
        jobs = [
            TerrainJob(i, dataset_terrain_seed(spec.seed, i), split, n)
            for i, n in zip(idx, counts, strict=True)
            if n > 0
        ]
        current: list[TerrainJob] = []
        for job in jobs:
            current.append(job)
            if sum(j.n_pairs for j in current) >= spec.pairs_per_shard:
                shards.append(ShardJob(split, len(shards), tuple(current)))
                current = []
        if current:
            shards.append(ShardJob(split, len(shards), tuple(current)))
    return shards


# --- one terrain -> pairs ----------------------------------------------------------------


@dataclass
class _Context:
    """What a worker builds once: terrain spec, ACE, perception model, configs."""

    cfg: dict[str, Any]
    spec: DatasetSpec
    config_hash: str

    def __post_init__(self) -> None:
        self.terrain_spec = spec_from_config(self.cfg["terrain"])
        self.rover = rover_from_config(self.cfg["rover"])
        self.ace = Ace(
            self.rover, AceParams.from_config(self.cfg.get("ace")), self.terrain_spec.resolution
        )
        self.perception = PerceptionConfig.from_config(self.cfg["perception"])
        near = min(self.spec.approach_view_range_m, self.perception.max_range)
        if near <= self.perception.min_range:
            raise DatasetConfigError(
                f"dataset.approach_view_range_m={near} must exceed perception.min_range="
                f"{self.perception.min_range}"
            )
        self.approach_perception = dataclasses.replace(self.perception, max_range=near)


def sample_rover_pose(
    truth: Grid, ace: Ace, rng: np.random.Generator, margin_m: float, tries: int, filtered=None
) -> tuple[Pose, bool]:
    """A uniformly drawn pose ``margin_m`` inside the map where ACE passes on the true terrain.

    Returns the pose and whether it is safe (False only if ``tries`` draws all failed).
    """
    x0, x1, y0, y1 = truth.extent
    if x1 - x0 <= 2 * margin_m or y1 - y0 <= 2 * margin_m:
        raise DatasetConfigError(
            f"terrain of {x1 - x0:.1f} m × {y1 - y0:.1f} m leaves no room for poses "
            f"{margin_m} m from its edge; raise terrain.size_m or lower dataset.edge_margin_m"
        )
    draws = np.stack(
        [
            rng.uniform(x0 + margin_m, x1 - margin_m, tries),
            rng.uniform(y0 + margin_m, y1 - margin_m, tries),
            rng.uniform(-math.pi, math.pi, tries),
        ],
        axis=1,
    )
    ok = ace.poses(truth, draws, filtered=filtered).passed
    i = int(np.argmax(ok)) if ok.any() else tries - 1
    return Pose.from_array(draws[i]), bool(ok[i])


def perceived_crop(truth: Grid, pose: Pose, ctx: _Context, rng: np.random.Generator) -> Grid:
    """The rover's local map at ``pose``: this view fused over views from its approach.

    A rover arriving at a pose has already seen the ground under and around it from earlier
    stops; one view alone would leave a ``min_range`` hole under the rover, which a drive
    never has. Earlier views are taken ``approach_views_m`` behind the pose along its heading
    (straight approach), with a shorter range (``approach_view_range_m``): they only need to
    cover the ground near the pose. Views are fused as the simulator fuses them (``MAP_FUSION``).
    """
    crop = truth.crop_centered(pose.x, pose.y, ctx.spec.crop_size)
    fused = Grid(np.full(crop.shape, np.nan, np.float32), crop.resolution, crop.origin)
    c, s = math.cos(pose.psi), math.sin(pose.psi)
    for back in sorted(ctx.spec.approach_views_m, reverse=True):
        view = Pose(pose.x - back * c, pose.y - back * s, pose.psi)
        view_map = perceive(truth, view, ctx.approach_perception, rng)
        fused = fuse(fused, view_map, inplace=True, method=MAP_FUSION)
    return fuse(fused, perceive(truth, pose, ctx.perception, rng), inplace=True, method=MAP_FUSION)


def generate_pairs(terrain: Terrain, job: TerrainJob, ctx: _Context) -> list[schema.Sample]:
    """All pairs of one terrain."""
    truth = terrain.grid
    truth_filters = ctx.ace.filtered(truth)
    meta = terrain.meta
    out = []
    for s in range(job.n_pairs):
        sample_seed = int(
            np.random.SeedSequence([job.seed, s]).generate_state(1, np.uint64)[0] >> 1
        )
        rng = np.random.default_rng(sample_seed)
        pose, safe = sample_rover_pose(
            truth, ctx.ace, rng, ctx.spec.edge_margin_m, ctx.spec.pose_tries, truth_filters
        )
        crop = perceived_crop(truth, pose, ctx, rng)
        amap = ctx.ace.map(crop, bounds=False)
        z_ref = float(truth.height_at(np.array(pose.x), np.array(pose.y)))
        fail = amap.fail
        out.append(
            schema.Sample(
                height=crop.height - np.float32(z_ref),
                ceiling=crop.layers[CEILING_LAYER] - np.float32(z_ref),
                variance=crop.layers[VARIANCE_LAYER],
                fail=fail,
                ace_cost=amap.cost,
                meta={
                    "terrain_index": job.index,
                    "terrain_seed": job.seed,
                    "sample_index": s,
                    "sample_seed": sample_seed,
                    "terrain_class": schema.TERRAIN_CLASSES.index(meta.terrain_class),
                    "slope_deg": meta.slope_deg,
                    "slope_azimuth_deg": meta.slope_azimuth_deg,
                    "k": meta.k,
                    "rms_height_m": meta.rms_height_m,
                    "pose_x": pose.x,
                    "pose_y": pose.y,
                    "pose_psi": pose.psi,
                    "z_ref": z_ref,
                    "pose_safe": int(safe),
                    "known_fraction": float(np.isfinite(crop.height).mean()),
                    "fail_fraction": float(fail.mean()),
                },
            )
        )
    return out


_CTX: _Context | None = None


def _init_worker(cfg: dict[str, Any], spec: DatasetSpec, config_hash: str) -> None:
    global _CTX
    _CTX = _Context(cfg, spec, config_hash)


def _init_pool_worker(cfg: dict[str, Any], spec: DatasetSpec, config_hash: str) -> None:
    init_worker()  # dies with the parent; Ctrl-C is the parent's to handle
    _init_worker(cfg, spec, config_hash)


def _run_shard(job: ShardJob, root: str) -> tuple[str, int, float]:
    """Worker: generate and write one shard; returns (path, pairs, seconds)."""
    assert _CTX is not None, "worker not initialised"
    t0 = time.perf_counter()
    samples = []
    for tj in job.terrains:
        terrain = generate_terrain(_CTX.terrain_spec, tj.seed)
        samples.extend(generate_pairs(terrain, tj, _CTX))
    path = job.path(Path(root))
    attrs = {
        "resolution": _CTX.terrain_spec.resolution,
        "crop_size": _CTX.spec.crop_size,
        "n_headings": 8,
        "heading_convention": schema.HEADING_CONVENTION,
        "rover_config": json.dumps(_CTX.cfg["rover"], sort_keys=True),
        "config": json.dumps(_CTX.cfg, sort_keys=True),
        "config_hash": _CTX.config_hash,
        "code_version": code_version(),
        "split": job.split,
        "terrain_indices": np.array([t.index for t in job.terrains], np.int64),
    }
    schema.write_shard(path, samples, attrs, _CTX.spec.compression)
    return str(path), len(samples), time.perf_counter() - t0


def dataset_config_hash(cfg: Mapping[str, Any]) -> str:
    """Hash of everything that changes the samples (not out_dir, workers or compression)."""
    keep = {k: cfg.get(k) for k in ("terrain", "rover", "ace", "perception")}
    keep["dataset"] = {
        k: v
        for k, v in dict(cfg["dataset"]).items()
        if k not in ("out_dir", "workers", "compression", "pairs_per_shard", "on_config_change")
    }
    keep["dataset"]["pairs_per_shard"] = cfg["dataset"].get("pairs_per_shard")  # shard layout
    # Labels come from this code: a changed ACE means new shards.
    keep["code"] = source_hash("ace", "terrain", "data", "perception", "grid.py")
    return fingerprint(keep)


def make_dataset(cfg: Any, progress: bool = True) -> dict[str, Any]:
    """Generate (or finish) the dataset described by a root config; returns the index.

    ``cfg`` holds the groups ``terrain``, ``rover``, ``ace``, ``perception`` and ``dataset``
    (``conf/make_dataset.yaml``).
    """
    cfg = as_dict(cfg, "make_dataset")
    for group in ("terrain", "rover", "perception", "dataset"):
        if group not in cfg:
            raise DatasetConfigError(f"config has no '{group}' group; see conf/make_dataset.yaml")
    terrain_spec = spec_from_config(cfg["terrain"])
    spec = DatasetSpec.from_config(cfg["dataset"], terrain_spec.resolution)
    _Context(cfg, spec, "")  # validate rover/ace/perception in this process: fail fast
    root = Path(spec.out_dir)
    root.mkdir(parents=True, exist_ok=True)
    for stale in root.glob("*/shard-*.h5.tmp-*"):
        stale.unlink()  # left by a killed run; never a finished shard
    config_hash = dataset_config_hash(cfg)
    (root / schema.INDEX_FILE).unlink(missing_ok=True)  # stale until this run finishes
    if spec.on_config_change == "restart":
        for old in root.glob("*/shard-*.h5"):
            if schema.shard_config_hash(old) != config_hash:
                old.unlink()  # another config's (or unreadable) shard: regenerated below
    shards = plan_dataset(spec)
    todo = [s for s in shards if not schema.shard_is_complete(s.path(root), s.n_pairs, config_hash)]
    done_pairs = sum(s.n_pairs for s in shards) - sum(s.n_pairs for s in todo)
    t0 = time.perf_counter()
    bar = tqdm(
        total=spec.n_pairs,
        initial=done_pairs,
        unit="pair",
        desc=f"dataset {root}",
        disable=not progress,
    )
    if spec.workers <= 1:
        _init_worker(cfg, spec, config_hash)
        for job in todo:
            _, n, _ = _run_shard(job, str(root))
            bar.update(n)
    else:
        with ProcessPoolExecutor(
            max_workers=spec.workers,
            mp_context=get_context("spawn"),
            initializer=_init_pool_worker,
            initargs=(cfg, spec, config_hash),
        ) as pool:
            try:
                with sigint_ignored():  # the workers start here (see mlnav.workers)
                    futures = [pool.submit(_run_shard, job, str(root)) for job in todo]
                for fut in as_completed(futures):
                    _, n, _ = fut.result()
                    bar.update(n)
            except BaseException:
                # Stop at once (an error, or an interrupt): finished shards stay; the ones in
                # flight leave temp files, never renamed, swept by the next run.
                stop_executor(pool)
                bar.close()
                raise
    bar.close()
    elapsed = time.perf_counter() - t0
    index = _build_index(root, shards, spec, cfg, config_hash)
    index["generation_seconds_this_run"] = elapsed
    index["pairs_generated_this_run"] = spec.n_pairs - done_pairs
    write_json_atomic(root / schema.INDEX_FILE, index)
    return index


def _build_index(
    root: Path, shards: list[ShardJob], spec: DatasetSpec, cfg: dict, config_hash: str
) -> dict[str, Any]:
    splits: dict[str, Any] = {}
    for split in schema.SPLITS:
        mine = [s for s in shards if s.split == split]
        splits[split] = {
            "shards": [str(s.path(root).relative_to(root)) for s in mine],
            "n_pairs": sum(s.n_pairs for s in mine),
            "terrain_indices": [t.index for s in mine for t in s.terrains],
            "terrain_seeds": [t.seed for s in mine for t in s.terrains],
        }
    return {
        "schema_version": schema.SCHEMA_VERSION,
        "config_hash": config_hash,
        "ace_version": ACE_VERSION,  # the labels' meaning (mlnav.ace)
        "code_version": code_version(),
        "resolution": spec_from_config(cfg["terrain"]).resolution,
        "crop_size": spec.crop_size,
        "n_headings": 8,
        "heading_convention": schema.HEADING_CONVENTION,
        "n_pairs": spec.n_pairs,
        "n_terrains": spec.n_terrains,
        "splits": splits,
        "dataset": asdict(spec),
    }
