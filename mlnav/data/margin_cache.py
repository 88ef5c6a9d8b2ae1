"""A cache of the training labels' ACE decision margins (``data.margin_cache``).

The auxiliary margin regression (``train.margin_weight``) needs every training sample's
decision margins (:mod:`mlnav.ace.margin`): ACE with its bounds, about 0.1 s per paper-scale
crop. Recomputed per sample and epoch, that nearly doubles a CPU training step at paper scale
(batch 16, 2 cores: 2.4 s, against 1.6 s reading them from here and 1.26 s without the
regression); computed once here (9,500 crops: 9.6 min on 2 processes, 8.9 GB), every epoch
reads them back.

Layout: ``<cache>/<split>/shard-NNNNN.h5``, one file per dataset shard, dataset ``margin``
(N, 8, C, C) float16, clipped to ±1 (a whole limit: the regression's scale is at most that),
NaN where no limit decides the label; attributes ``dataset_hash``, ``n_samples`` and
``complete`` (the last write). Each file is written to a temp name and renamed, so an
interrupted build resumes at the first missing shard; a cache of another dataset is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

MARGIN_CLIP = 1.0
DATASET = "margin"


def cache_file(cache_dir: Path, shard: Path) -> Path:
    """The cache file of one dataset shard (same split folder and name)."""
    return Path(cache_dir) / shard.parent.name / shard.name


def _is_complete(path: Path, n_samples: int, dataset_hash: str) -> bool:
    from mlnav.data.schema import h5_is_complete

    return h5_is_complete(
        path,
        n_samples,
        "dataset_hash",
        dataset_hash,
        fix=f"is a margin cache that belongs to another dataset — delete {path.parent.parent} "
        "or set data.margin_cache to a new folder",
    )


def crop_margins(ace: Any, height: np.ndarray, ceiling: np.ndarray) -> np.ndarray:
    """(8, C, C) float32 decision margins of the labels of a raw (height, ceiling) crop: ACE
    (an :class:`~mlnav.ace.ace.Ace` of the dataset's rover) recomputed with its bounds."""
    from mlnav.ace.margin import decision_margin
    from mlnav.grid import CEILING_LAYER, Grid

    grid = Grid(height, ace.resolution, layers={CEILING_LAYER: ceiling})
    return decision_margin(ace.map(grid).result, ace.rover)


def _build_shard(shard: Path, path: Path, ace: Any, dataset_hash: str) -> int:
    """Write the cache file ``path`` of ``shard`` (temp file, then rename); returns its crops."""
    import cv2

    cv2.setNumThreads(1)  # one process per core (build_margin_cache's workers)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with h5py.File(shard, "r") as src, h5py.File(tmp, "w") as dst:
        n, c = int(src.attrs["n_samples"]), src["height"].shape[-1]
        out = dst.create_dataset(
            DATASET, (n, 8, c, c), np.float16, chunks=(1, 8, c, c), compression="lzf"
        )
        for i in range(n):
            margin = crop_margins(ace, src["height"][i], src["ceiling"][i])
            out[i] = np.clip(margin, -MARGIN_CLIP, MARGIN_CLIP)
        dst.attrs.update({"dataset_hash": dataset_hash, "n_samples": n, "shard": shard.name})
        dst.attrs["complete"] = True
    tmp.replace(path)
    return n


def build_margin_cache(
    shards: list[Path],
    ace: Any,
    cache_dir: str | Path,
    dataset_hash: str,
    workers: int = 1,
    progress: bool = True,
) -> Path:
    """Write the missing cache files of dataset ``shards`` under ``cache_dir``, one process
    per shard on up to ``workers`` cores; complete files are kept. Returns ``cache_dir``."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from tqdm import tqdm

    cache_dir = Path(cache_dir)
    todo = []
    for shard in shards:
        with h5py.File(shard, "r") as f:
            n = int(f.attrs["n_samples"])
        if not _is_complete(cache_file(cache_dir, shard), n, dataset_hash):
            todo.append((shard, n))
    if not todo:
        return cache_dir
    bar = tqdm(
        total=sum(n for _, n in todo), desc="margin cache", unit="crop", disable=not progress
    )
    if workers <= 1:
        for shard, _ in todo:
            bar.update(_build_shard(shard, cache_file(cache_dir, shard), ace, dataset_hash))
    else:
        with ProcessPoolExecutor(workers) as pool:
            jobs = [
                pool.submit(_build_shard, shard, cache_file(cache_dir, shard), ace, dataset_hash)
                for shard, _ in todo
            ]
            for job in as_completed(jobs):
                bar.update(job.result())
    bar.close()
    return cache_dir
